// Starts Foxglove Studio 1.48 in the page, as Foxglove's web app (packages/studio-web) does,
// from the exports of @foxglove/studio-base's UMD bundle (globals on `self`).
//
// What differs from Foxglove's web app, on purpose:
//  - the app configuration lives in memory with fixed defaults (no telemetry, no sign-in
//    prompt, no open dialog at start-up, UTC), so every check starts the same;
//  - layouts live in memory (an ILayoutStorage), seeded with the layout studio-check.mjs
//    was given (/gaze-check/config.json), which is then the current layout.
// window.__gazeCheck tells studio-check.mjs how far the start got.
"use strict";
(async function main() {
  const state = (window.__gazeCheck = { started: Date.now(), rendered: false, error: undefined });
  const root = document.getElementById("root");
  try {
    const config = await (await fetch("/gaze-check/config.json", { cache: "no-store" })).json();
    const S = self;
    const needed = [
      "App",
      "AppSetting",
      "IdbExtensionLoader",
      "McapLocalDataSourceFactory",
      "RemoteDataSourceFactory",
      "Ros1LocalBagDataSourceFactory",
      "Ros2LocalBagDataSourceFactory",
      "FoxgloveWebSocketDataSourceFactory",
      "RosbridgeDataSourceFactory",
      "UlogLocalDataSourceFactory",
      "initI18n",
      "waitForFonts",
      "overwriteFetch",
    ];
    const missing = needed.filter((name) => S[name] == undefined);
    if (missing.length > 0 || typeof React === "undefined" || typeof ReactDOM === "undefined") {
      throw new Error(
        `the Studio bundle or React did not load (missing: ${missing.concat(typeof React === "undefined" ? ["React"] : []).join(", ")})`,
      );
    }
    const AppSetting = S.AppSetting;

    class MemoryAppConfiguration {
      constructor(values) {
        this.values = new Map(Object.entries(values));
        this.listeners = new Map();
      }
      get(key) {
        return this.values.get(key);
      }
      async set(key, value) {
        this.values.set(key, value);
        for (const cb of [...(this.listeners.get(key) ?? [])]) cb(value);
      }
      addChangeListener(key, cb) {
        if (!this.listeners.has(key)) this.listeners.set(key, new Set());
        this.listeners.get(key).add(cb);
      }
      removeChangeListener(key, cb) {
        this.listeners.get(key)?.delete(cb);
      }
    }

    class MemoryLayoutStorage {
      constructor() {
        this.byNamespace = new Map();
      }
      ns(namespace) {
        if (!this.byNamespace.has(namespace)) this.byNamespace.set(namespace, new Map());
        return this.byNamespace.get(namespace);
      }
      async list(namespace) {
        return [...this.ns(namespace).values()];
      }
      async get(namespace, id) {
        return this.ns(namespace).get(id);
      }
      async put(namespace, layout) {
        this.ns(namespace).set(layout.id, layout);
        return layout;
      }
      async delete(namespace, id) {
        this.ns(namespace).delete(id);
      }
      async migrateUnnamespacedLayouts() {}
      async importLayouts({ fromNamespace, toNamespace }) {
        for (const layout of await this.list(fromNamespace)) {
          await this.put(toNamespace, layout);
          await this.delete(fromNamespace, layout.id);
        }
      }
    }

    const appConfiguration = new MemoryAppConfiguration({
      [AppSetting.COLOR_SCHEME]: config.colorScheme ?? "dark",
      [AppSetting.TIMEZONE]: "UTC",
      [AppSetting.TELEMETRY_ENABLED]: false,
      [AppSetting.CRASH_REPORTING_ENABLED]: false,
      [AppSetting.UPDATES_ENABLED]: false,
      [AppSetting.HIDE_SIGN_IN_PROMPT]: true,
      [AppSetting.SHOW_OPEN_DIALOG_ON_STARTUP]: false,
      [AppSetting.LAUNCH_PREFERENCE]: "web",
      [AppSetting.SHOW_DEBUG_PANELS]: false,
    });
    const layoutStorage = new MemoryLayoutStorage();
    if (config.layout) {
      const now = new Date().toISOString();
      await layoutStorage.put("local", {
        id: config.layoutId,
        name: config.layoutName ?? "gaze check",
        permission: "CREATOR_WRITE",
        baseline: { data: config.layout, savedAt: now },
        working: undefined,
        syncInfo: undefined,
      });
      // CurrentLayoutProvider restores the profile's current layout (and the URL's layoutId
      // selects it too).
      localStorage.setItem("studio.profile-data", JSON.stringify({ currentLayoutId: config.layoutId }));
    }

    S.overwriteFetch();
    await S.waitForFonts();
    await S.initI18n();

    const dataSources = [
      new S.Ros1LocalBagDataSourceFactory(),
      new S.Ros2LocalBagDataSourceFactory(),
      new S.FoxgloveWebSocketDataSourceFactory(),
      new S.RosbridgeDataSourceFactory(),
      new S.UlogLocalDataSourceFactory(),
      new S.McapLocalDataSourceFactory(),
      new S.RemoteDataSourceFactory(),
    ];
    const extensionLoaders = [new S.IdbExtensionLoader("org"), new S.IdbExtensionLoader("local")];
    const app = React.createElement(S.App, {
      deepLinks: [window.location.href],
      dataSources,
      appConfiguration,
      layoutStorage,
      extensionLoaders,
      enableGlobalCss: true,
    });
    ReactDOM.render(React.createElement(React.StrictMode, null, app), root);
    state.rendered = true;
  } catch (error) {
    state.error = String(error && error.stack ? error.stack : error);
    root.textContent = `gaze check: Foxglove Studio did not start: ${error}`;
    console.error(error);
  }
})();
