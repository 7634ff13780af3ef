// Shared by studio-check.mjs and mcap-check.mjs: finds the npm packages that
// scripts/foxglove-packages.sh installed outside the checkout, and loads them from there.
//
// ESM `import` ignores NODE_PATH, so the packages are loaded with a `require` rooted at the
// cache directory: $GAZE_FOXGLOVE_CACHE, else $HOME/.cache/gaze/foxglove.
import { createRequire } from "node:module";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";

export const CACHE_DIR =
  process.env.GAZE_FOXGLOVE_CACHE || path.join(os.homedir(), ".cache", "gaze", "foxglove");
export const NODE_MODULES = path.join(CACHE_DIR, "node_modules");

let cachedRequire;

/** A `require` that resolves packages in the cache's node_modules, or exits with a hint. */
export function cacheRequire() {
  if (cachedRequire) {
    return cachedRequire;
  }
  if (!fs.existsSync(path.join(NODE_MODULES, "@foxglove", "studio-base", "package.json"))) {
    fail(
      `the npm packages are not installed in ${CACHE_DIR}: run scripts/foxglove-packages.sh ` +
        `(or set GAZE_FOXGLOVE_CACHE to where it installed them)`,
    );
  }
  cachedRequire = createRequire(path.join(CACHE_DIR, "package.json"));
  return cachedRequire;
}

/** Loads a package from the cache (CommonJS entry point). */
export function load(name) {
  try {
    return cacheRequire()(name);
  } catch (error) {
    fail(`cannot load ${name} from ${NODE_MODULES}: ${error.message}; run scripts/foxglove-packages.sh`);
  }
}

/** The installed version of a package, or undefined. */
export function versionOf(name) {
  try {
    return JSON.parse(fs.readFileSync(path.join(NODE_MODULES, name, "package.json"), "utf8"))
      .version;
  } catch {
    return undefined;
  }
}

/** The directory of an installed package. */
export function packageDir(name) {
  return path.join(NODE_MODULES, name);
}

export function fail(message, code = 2) {
  process.stderr.write(`${path.basename(process.argv[1] ?? "check")}: ${message}\n`);
  process.exit(code);
}

/** JSON.stringify that writes bigints as numbers when safe, else as strings. */
export function toJson(value, indent = 2) {
  return JSON.stringify(
    value,
    (_key, v) =>
      typeof v === "bigint" ? (v <= BigInt(Number.MAX_SAFE_INTEGER) ? Number(v) : String(v)) : v,
    indent,
  );
}

/**
 * Studio 1.48's own parseJsonSchema (from @foxglove/mcap-support, which Studio bundles into
 * @foxglove/studio-base/assets/*.js and does not publish separately). The function is cut
 * out of the installed bundle verbatim, between webpack's module markers, and evaluated
 * with the one import it uses (@protobufjs/base64). Returns { parseJsonSchema, source }.
 */
export function loadStudioParseJsonSchema() {
  const assets = path.join(packageDir("@foxglove/studio-base"), "assets");
  const begin = ";// CONCATENATED MODULE: ../mcap-support/src/parseJsonSchema.ts";
  for (const name of fs.readdirSync(assets).sort()) {
    if (!name.endsWith(".js") || name === "index.js") {
      continue;
    }
    const text = fs.readFileSync(path.join(assets, name), "utf8");
    const start = text.indexOf(begin);
    if (start < 0) {
      continue;
    }
    const rest = text.slice(start + begin.length);
    const endMatch = rest.match(/\n(\/\/ EXTERNAL MODULE:|;\/\/ CONCATENATED MODULE:)/);
    if (!endMatch) {
      throw new Error(`end of parseJsonSchema not found in ${name}`);
    }
    const body = rest.slice(0, endMatch.index);
    if (!/function parseJsonSchema\(rootJsonSchema, rootTypeName\)/.test(body)) {
      throw new Error(`unexpected parseJsonSchema source in ${name}`);
    }
    // The bundle calls the base64 helper as `base64.length` / `base64.decode`, the webpack
    // name of its import of @protobufjs/base64.
    const base64 = load("@protobufjs/base64");
    // eslint-disable-next-line no-new-func
    const parseJsonSchema = new Function("base64", `${body}\nreturn parseJsonSchema;`)(base64);
    return { parseJsonSchema, source: `@foxglove/studio-base/assets/${name}` };
  }
  throw new Error("parseJsonSchema not found in @foxglove/studio-base/assets");
}
