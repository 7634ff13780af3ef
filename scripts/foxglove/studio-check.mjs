#!/usr/bin/env node
// studio-check.mjs FILE.mcap [--layout LAYOUT.json] [--screenshot OUT.png] [--json]
//                  [--expect-topics INFO.json|-] [--gaze BIN] [--timeout S] [--settle S]
//                  [--color-scheme dark|light] [--chromium PATH] [--serve]
//
// Opens a recording in Foxglove Studio 1.48 — the web build in the npm package
// @foxglove/studio-base@1.48.0 (assets/index.js), started by web/studio-entry.js — in
// headless Chromium (puppeteer-core, /usr/bin/chromium), exactly as a person would with
// "Open connection → Remote file": the page and the file come from a small HTTP server on
// 127.0.0.1 that answers Range requests (206, Accept-Ranges, Content-Range, CORS), and the
// page is index.html?ds=remote-file&ds.url=http://127.0.0.1:PORT/data/FILE.mcap.
//
// When the file has loaded and the problem list has stopped changing, it reports what the
// Data source sidebar shows: every entry of its Problems tab, the start time, end time and
// duration, and the topics of its Topics tab; and takes a screenshot (with the layout, when
// one is given). Exit 0 only if Studio lists no problem, shows the times, and lists every
// expected topic (--expect-topics: `gaze info FILE --json` output, or --gaze BIN to run it);
// else 1 with the reasons; 2 on usage or set-up errors (Studio's UI did not appear, ...).
//
// --serve keeps the server up (and prints the URL) for a person's own browser instead.
//
// Given ws://HOST:PORT in place of a file, it opens a live connection instead (`gaze run
// --live`): "Open connection → Foxglove WebSocket", the deep link
// index.html?ds=foxglove-websocket&ds.url=ws://HOST:PORT, and reports the same sidebar
// (--expect-topics then takes the topics from a file; --gaze is for files only).
import { execFileSync } from "node:child_process";
import fs from "node:fs";
import http from "node:http";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";

import { fail, load, packageDir, toJson, versionOf } from "./lib.mjs";

const HERE = path.dirname(fileURLToPath(import.meta.url));
const USAGE =
  "usage: studio-check.mjs FILE.mcap [--layout LAYOUT.json] [--screenshot OUT.png] [--json]\n" +
  "         [--expect-topics INFO.json|-] [--gaze BIN] [--timeout SECONDS] [--settle SECONDS]\n" +
  "         [--color-scheme dark|light] [--chromium PATH] [--serve]";
const CHROMIUM_FLAGS = [
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  // WebGL (the 3D and image panels) on the CPU, as --disable-gpu leaves it off otherwise
  "--enable-unsafe-swiftshader",
  "--use-angle=swiftshader",
];
const VIEWPORT = { width: 1600, height: 1000 };

function parseArgs(argv) {
  const a = {
    file: undefined,
    layout: undefined,
    screenshot: undefined,
    json: false,
    expectTopics: undefined,
    gaze: undefined,
    timeout: 60,
    settle: 4,
    colorScheme: "dark",
    chromium: process.env.CHROMIUM || "/usr/bin/chromium",
    serve: false,
  };
  const value = (i, name) => {
    if (i >= argv.length) fail(`${name} needs a value\n${USAGE}`);
    return argv[i];
  };
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    switch (arg) {
      case "--layout":
        a.layout = value(++i, arg);
        break;
      case "--screenshot":
        a.screenshot = value(++i, arg);
        break;
      case "--json":
        a.json = true;
        break;
      case "--expect-topics":
        a.expectTopics = value(++i, arg);
        break;
      case "--gaze":
        a.gaze = value(++i, arg);
        break;
      case "--timeout":
      case "--settle": {
        const n = Number(value(++i, arg));
        if (!(n > 0)) fail(`${arg} needs a positive number of seconds`);
        a[arg.slice(2)] = n;
        break;
      }
      case "--color-scheme":
        a.colorScheme = value(++i, arg);
        if (!["dark", "light"].includes(a.colorScheme)) fail("--color-scheme is dark or light");
        break;
      case "--chromium":
        a.chromium = value(++i, arg);
        break;
      case "--serve":
        a.serve = true;
        break;
      case "-h":
      case "--help":
        process.stdout.write(`${USAGE}\n`);
        process.exit(0);
        break;
      default:
        if (arg.startsWith("-")) fail(`unknown option ${arg}\n${USAGE}`);
        if (a.file != undefined) fail(`one file only\n${USAGE}`);
        a.file = arg;
    }
  }
  if (a.file == undefined) fail(USAGE);
  return a;
}

const args = parseArgs(process.argv.slice(2));
const t0 = Date.now();
const elapsed = () => Math.round((Date.now() - t0) / 100) / 10;
const log = (msg) => {
  if (!args.json || process.env.GAZE_CHECK_VERBOSE) process.stderr.write(`studio-check: [${elapsed()} s] ${msg}\n`);
};

// ---------------------------------------------------------------- inputs
// A live connection (ws://…) or a file.
const liveUrl = /^wss?:\/\//.test(args.file) ? args.file : undefined;
const file = liveUrl ? undefined : path.resolve(args.file);
if (liveUrl && args.gaze) fail("--gaze reads a file's topics; with a live connection give --expect-topics");
if (file && (!fs.existsSync(file) || !fs.statSync(file).isFile())) fail(`no such file: ${file}`);
if (file && path.extname(file) !== ".mcap") fail(`${file}: Studio's remote-file source needs a name ending in .mcap`);

let layout;
let layoutName;
if (args.layout) {
  try {
    layout = JSON.parse(fs.readFileSync(args.layout, "utf8"));
  } catch (error) {
    fail(`cannot read the layout ${args.layout}: ${error.message}`);
  }
  // An exported Studio layout is the LayoutData itself; accept {data: LayoutData} too.
  if (layout && layout.configById == undefined && layout.data?.configById != undefined) layout = layout.data;
  if (!layout || typeof layout.configById !== "object" || layout.layout == undefined) {
    fail(`${args.layout} is not a Foxglove Studio layout (an exported layout has configById and layout)`);
  }
  layoutName = path.basename(args.layout, ".json");
}

let expectedTopics;
if (args.expectTopics || args.gaze) {
  let info;
  try {
    const text = args.gaze
      ? execFileSync(args.gaze, ["info", file, "--json"], { encoding: "utf8", maxBuffer: 64 << 20 })
      : fs.readFileSync(args.expectTopics === "-" ? 0 : args.expectTopics, "utf8");
    info = JSON.parse(text);
  } catch (error) {
    fail(`cannot get the expected topics: ${error.message}`);
  }
  if (!Array.isArray(info.topics)) fail("the expected topics need `gaze info FILE --json` output (a `topics` list)");
  expectedTopics = info.topics.map((t) => (typeof t === "string" ? t : t.topic));
}

if (!fs.existsSync(args.chromium)) {
  fail(`no Chromium at ${args.chromium}: run scripts/foxglove-packages.sh (apt-get install chromium)`);
}
const studioAssets = path.join(packageDir("@foxglove/studio-base"), "assets");
const puppeteer = load("puppeteer-core");
if (!fs.existsSync(path.join(studioAssets, "index.js"))) {
  fail(`${studioAssets}/index.js is missing: run scripts/foxglove-packages.sh`);
}

// ---------------------------------------------------------------- HTTP server
const MIME = {
  ".html": "text/html; charset=utf-8",
  ".js": "text/javascript; charset=utf-8",
  ".json": "application/json; charset=utf-8",
  ".wasm": "application/wasm",
  ".png": "image/png",
  ".svg": "image/svg+xml",
  ".ttf": "font/ttf",
  ".woff": "font/woff",
  ".woff2": "font/woff2",
  ".css": "text/css; charset=utf-8",
  ".mcap": "application/octet-stream",
};
const dataName = file ? encodeURIComponent(path.basename(file)) : undefined;
const httpStats = { requests: 0, rangeRequests: 0, fullRequests: 0, dataBytes: 0, notFound: [] };
const layoutId = "gaze-check-layout";

function routes(urlPath) {
  const react = packageDir("react");
  const reactDom = packageDir("react-dom");
  if (urlPath === "/" || urlPath === "/index.html") return path.join(HERE, "web", "index.html");
  if (urlPath === "/studio-entry.js") return path.join(HERE, "web", "studio-entry.js");
  if (urlPath === "/vendor/react.production.min.js") return path.join(react, "umd", "react.production.min.js");
  if (urlPath === "/vendor/react-dom.production.min.js") return path.join(reactDom, "umd", "react-dom.production.min.js");
  if (urlPath.startsWith("/studio/")) {
    const name = decodeURIComponent(urlPath.slice("/studio/".length));
    if (name.includes("/") || name.includes("\\") || name.startsWith(".")) return undefined;
    return path.join(studioAssets, name);
  }
  if (file && urlPath === `/data/${dataName}`) return file;
  return undefined;
}

function setCors(res) {
  res.setHeader("Access-Control-Allow-Origin", "*");
  res.setHeader("Access-Control-Allow-Methods", "GET, HEAD, OPTIONS");
  res.setHeader("Access-Control-Allow-Headers", "Range, Content-Type, Cache-Control");
  res.setHeader("Access-Control-Expose-Headers", "Accept-Ranges, Content-Range, Content-Length, ETag, Last-Modified");
}

/** Parses one `bytes=` range against a size: {start, end} (inclusive), "unsatisfiable", or undefined (serve all). */
function parseRange(header, size) {
  const m = /^bytes=(\d*)-(\d*)$/.exec(header.trim());
  if (!m) return undefined; // multiple ranges or another unit: answer with the whole file (RFC 9110 allows it)
  let start;
  let end;
  if (m[1] === "" && m[2] === "") return undefined;
  if (m[1] === "") {
    const suffix = Number(m[2]);
    if (suffix === 0) return "unsatisfiable";
    start = Math.max(0, size - suffix);
    end = size - 1;
  } else {
    start = Number(m[1]);
    end = m[2] === "" ? size - 1 : Math.min(Number(m[2]), size - 1);
    if (m[2] !== "" && Number(m[2]) < start) return undefined; // invalid: ignore the header
  }
  if (start >= size) return "unsatisfiable";
  return { start, end };
}

function serveFile(req, res, filePath, { ranges }) {
  let stat;
  try {
    stat = fs.statSync(filePath);
    if (!stat.isFile()) throw new Error("not a file");
  } catch {
    httpStats.notFound.push(req.url);
    res.writeHead(404, { "Content-Type": "text/plain" }).end("not found\n");
    return;
  }
  const size = stat.size;
  const headers = {
    "Content-Type": MIME[path.extname(filePath)] ?? "application/octet-stream",
    "Last-Modified": stat.mtime.toUTCString(),
    ETag: `"${stat.size.toString(16)}-${Math.floor(stat.mtimeMs).toString(16)}"`,
    "Cache-Control": "no-store",
  };
  if (ranges) headers["Accept-Ranges"] = "bytes";
  let status = 200;
  let start = 0;
  let end = size - 1;
  const isData = filePath === file;
  if (ranges && req.headers.range) {
    const r = parseRange(req.headers.range, size);
    if (r === "unsatisfiable") {
      res.writeHead(416, { ...headers, "Content-Range": `bytes */${size}` }).end();
      return;
    }
    if (r) {
      status = 206;
      ({ start, end } = r);
      headers["Content-Range"] = `bytes ${start}-${end}/${size}`;
      if (isData) httpStats.rangeRequests++;
    }
  }
  if (status === 200 && isData) httpStats.fullRequests++;
  const length = size === 0 ? 0 : end - start + 1;
  headers["Content-Length"] = String(length);
  res.writeHead(status, headers);
  if (req.method === "HEAD" || length === 0) {
    res.end();
    return;
  }
  const stream = fs.createReadStream(filePath, { start, end });
  stream.on("data", (chunk) => {
    if (isData) httpStats.dataBytes += chunk.length;
  });
  stream.on("error", () => res.destroy());
  res.on("close", () => stream.destroy()); // Studio aborts its first, whole-file GET at once
  stream.pipe(res);
}

function startServer() {
  const server = http.createServer((req, res) => {
    httpStats.requests++;
    setCors(res);
    const url = new URL(req.url, "http://127.0.0.1");
    if (req.method === "OPTIONS") {
      res.writeHead(204).end();
      return;
    }
    if (req.method !== "GET" && req.method !== "HEAD") {
      res.writeHead(405, { Allow: "GET, HEAD, OPTIONS" }).end();
      return;
    }
    if (url.pathname === "/gaze-check/config.json") {
      const body = JSON.stringify({ layout: layout ?? null, layoutId, layoutName, colorScheme: args.colorScheme });
      res.writeHead(200, { "Content-Type": MIME[".json"], "Cache-Control": "no-store" }).end(body);
      return;
    }
    if (url.pathname === "/favicon.ico") {
      res.writeHead(204).end();
      return;
    }
    const target = routes(url.pathname);
    if (!target) {
      httpStats.notFound.push(req.url);
      res.writeHead(404, { "Content-Type": "text/plain" }).end("not found\n");
      return;
    }
    serveFile(req, res, target, { ranges: target === file });
  });
  server.keepAliveTimeout = 1000;
  return new Promise((resolve, reject) => {
    server.once("error", reject);
    server.listen(0, "127.0.0.1", () => resolve(server));
  });
}

// ---------------------------------------------------------------- what the page shows
/** Runs in the page: what the Data source sidebar shows now. */
function snapshotInPage() {
  const text = (el) => (el ? (el.innerText ?? el.textContent ?? "").trim() : "");
  const overlines = [...document.querySelectorAll(".MuiTypography-overline")];
  // The labels are upper-cased by CSS: match their textContent, cut their innerText.
  const isLabel = (e, label) => (e.textContent ?? "").trim().toLowerCase() === label.toLowerCase();
  const field = (label, raw = false) => {
    const el = overlines.find((e) => isLabel(e, label));
    if (!el || !el.parentElement) return { present: false, value: null, loading: false };
    const parent = el.parentElement;
    const loading = parent.querySelector(".MuiSkeleton-root") != null;
    // raw: the source's name is cut into spans to truncate it in the middle
    const value = raw
      ? (parent.textContent ?? "").slice((el.textContent ?? "").length).trim()
      : text(parent).slice(text(el).length).replace(/\s+/g, " ").trim();
    return { present: true, value, loading };
  };
  const tabs = [...document.querySelectorAll('[role="tab"]')];
  const problemsTab = tabs.find((t) => text(t).startsWith("Problems"));
  const topicsTab = tabs.find((t) => text(t) === "Topics");
  const badge = problemsTab ? Number(text(problemsTab).replace(/^Problems\s*/, "")) || 0 : null;
  const container = problemsTab?.closest(".MuiTabs-root")?.parentElement;
  const topics = [...document.querySelectorAll('[data-topic][data-topic-stat="count"]')].map((el) => {
    const item = el.closest("li");
    const secondary = item?.querySelector(".MuiListItemText-secondary");
    const freq = item?.querySelector('[data-topic-stat="frequency"]');
    return {
      topic: el.getAttribute("data-topic"),
      schema: secondary ? text(secondary) : null,
      count: text(el),
      frequency: freq ? text(freq) : null,
    };
  });
  // (the icon bar on the left is a tab list too: look only at the sidebar's own tabs)
  const sidebarTabs = problemsTab ? [...problemsTab.closest('[role="tablist"]').querySelectorAll('[role="tab"]')] : [];
  const selectedTab = sidebarTabs.find((t) => t.getAttribute("aria-selected") === "true");
  let problems = null;
  if (selectedTab && selectedTab === problemsTab && container) {
    problems = [...container.querySelectorAll(".MuiListItemText-primary")].map((e) => text(e));
  }
  const body = text(document.body);
  return {
    entry: window.__gazeCheck ?? null,
    sidebar: overlines.some((e) => isLabel(e, "Start time")),
    source: field("Current source", true),
    start: field("Start time"),
    end: field("End time"),
    duration: field("Duration"),
    problemsBadge: badge,
    hasTabs: problemsTab != undefined,
    selectedTab: selectedTab ? text(selectedTab) : null,
    topics,
    topicsLoading: document.querySelector("li.loading") != null,
    noTopics: body.includes("No topics available"),
    errorShown: body.includes("An error occurred"),
    noProblemsText: body.includes("No problems found"),
    problems,
    hasTopicsTab: topicsTab != undefined,
  };
}

function clickTabInPage(name) {
  const tab = [...document.querySelectorAll('[role="tab"]')].find((t) =>
    (t.innerText ?? t.textContent ?? "").trim().startsWith(name),
  );
  if (!tab) return false;
  tab.click();
  return true;
}

const shown = (f) => f.present && !f.loading && f.value !== "" && f.value !== "—";

// ---------------------------------------------------------------- main
let server;
let browser;
let userDataDir;
let cleaned = false;

async function cleanup() {
  if (cleaned) return;
  cleaned = true;
  if (browser) {
    const proc = browser.process();
    await Promise.race([browser.close().catch(() => {}), new Promise((r) => setTimeout(r, 5000))]);
    if (proc && proc.exitCode == null && proc.signalCode == null) {
      try {
        proc.kill("SIGKILL");
      } catch {}
    }
  }
  if (server) {
    server.closeAllConnections?.();
    await new Promise((r) => server.close(() => r()));
  }
  if (userDataDir) fs.rmSync(userDataDir, { recursive: true, force: true });
}

for (const sig of ["SIGINT", "SIGTERM"]) {
  process.on(sig, () => {
    cleanup().finally(() => process.exit(130));
  });
}

async function main() {
  server = await startServer();
  const port = server.address().port;
  const base = `http://127.0.0.1:${port}`;
  const dataUrl = `${base}/data/${dataName}`;
  const query = liveUrl
    ? new URLSearchParams({ ds: "foxglove-websocket", "ds.url": liveUrl })
    : new URLSearchParams({ ds: "remote-file", "ds.url": dataUrl });
  if (layout) query.set("layoutId", layoutId);
  const pageUrl = `${base}/index.html?${query}`;
  log(`serving Studio ${versionOf("@foxglove/studio-base")} at ${base}, for ${liveUrl ?? file}`);

  if (args.serve) {
    process.stdout.write(`${pageUrl}\n`);
    log("--serve: open the URL above in a browser; Ctrl-C stops the server");
    await new Promise(() => {});
  }

  userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), "gaze-studio-check-"));
  const consoleLines = [];
  const pageErrors = [];
  const failedRequests = [];
  browser = await puppeteer.launch({
    executablePath: args.chromium,
    headless: true,
    userDataDir,
    args: [...CHROMIUM_FLAGS, `--window-size=${VIEWPORT.width},${VIEWPORT.height}`],
    defaultViewport: VIEWPORT,
    protocolTimeout: 60_000,
    timeout: 30_000,
  });
  const page = await browser.newPage();
  page.setDefaultTimeout(30_000);
  page.on("console", (msg) => {
    const type = msg.type();
    if (type === "error" || type === "warn" || type === "warning") {
      if (consoleLines.length < 200) consoleLines.push(`${type}: ${msg.text().slice(0, 500)}`);
    }
  });
  page.on("pageerror", (error) => pageErrors.push(String(error.message ?? error).slice(0, 500)));
  page.on("requestfailed", (req) => {
    const why = req.failure()?.errorText ?? "";
    if (!why.includes("ERR_ABORTED")) failedRequests.push(`${req.url()} ${why}`);
  });

  log(`opening ${pageUrl}`);
  await page.goto(pageUrl, { waitUntil: "domcontentloaded", timeout: 30_000 });

  const deadline = t0 + args.timeout * 1000;
  const reasons = [];
  let snap;
  let phase = "ui";
  let loadedAt;
  let atLoad = null;
  let lastBadge;
  let lastChange = Date.now();
  // Wait for the UI, then for the file, then for the problem list to settle.
  for (;;) {
    snap = await page.evaluate(snapshotInPage);
    const now = Date.now();
    if (snap.entry?.error) {
      reasons.push(`Studio did not start: ${snap.entry.error.split("\n")[0]}`);
      phase = "failed";
      break;
    }
    if (phase === "ui" && snap.sidebar) {
      phase = "loading";
      log("Studio's UI is up; waiting for the file to load");
    }
    if (phase === "loading") {
      const loaded =
        (shown(snap.start) && !snap.topicsLoading && (snap.topics.length > 0 || snap.noTopics)) ||
        snap.errorShown ||
        (snap.hasTabs && !snap.start.loading && !snap.topicsLoading && snap.selectedTab?.startsWith("Problems"));
      if (loaded) {
        phase = "settling";
        loadedAt = now;
        atLoad = {
          seconds: elapsed(),
          startTime: snap.start.value,
          endTime: snap.end.value,
          duration: snap.duration.value,
          topics: snap.topics.map((t) => t.topic),
          problems: snap.problemsBadge ?? 0,
        };
        lastBadge = snap.problemsBadge;
        lastChange = now;
        log(`loaded: start ${snap.start.value}, ${snap.topics.length} topics, ${snap.problemsBadge ?? 0} problems; letting it play for ${args.settle} s`);
      }
    }
    if (phase === "settling") {
      if (snap.problemsBadge !== lastBadge) {
        lastBadge = snap.problemsBadge;
        lastChange = now;
      }
      if (now - lastChange >= args.settle * 1000 && now - loadedAt >= args.settle * 1000) {
        phase = "done";
        break;
      }
    }
    if (now > deadline) {
      if (phase === "ui") {
        const shownText = await page
          .evaluate(() => (document.body?.innerText ?? "").replace(/\s+/g, " ").trim().slice(0, 300))
          .catch(() => "");
        reasons.push(
          `Studio's UI did not appear within ${args.timeout} s (no Data source sidebar); ` +
            `the page shows ${JSON.stringify(shownText)}` +
            (pageErrors.length ? `; page errors: ${pageErrors.slice(0, 3).join(" | ")}` : "") +
            (httpStats.notFound.length ? `; not found: ${httpStats.notFound.slice(0, 5).join(" ")}` : ""),
        );
      } else if (phase === "loading") {
        reasons.push(`the file did not finish loading within ${args.timeout} s`);
      } else {
        reasons.push(`the problem list was still changing after ${args.timeout} s`);
        phase = "done";
      }
      break;
    }
    await new Promise((r) => setTimeout(r, 250));
  }
  const uiUp = phase !== "ui" && phase !== "failed";

  // Problems tab: the entries verbatim.
  let problems = [];
  if (uiUp && snap.hasTabs) {
    await page.evaluate(clickTabInPage, "Problems");
    await new Promise((r) => setTimeout(r, 300));
    const withProblems = await page.evaluate(snapshotInPage);
    problems = withProblems.problems ?? [];
    if (withProblems.problemsBadge && problems.length !== withProblems.problemsBadge) {
      reasons.push(`the Problems tab shows ${withProblems.problemsBadge} problems but ${problems.length} were read`);
    }
    snap = { ...withProblems, topics: snap.topics.length ? snap.topics : withProblems.topics };
  }
  // Topics tab: the list (and the counts Studio shows).
  let topics = snap.topics;
  if (uiUp && snap.hasTopicsTab) {
    await page.evaluate(clickTabInPage, "Topics");
    await new Promise((r) => setTimeout(r, 300));
    const t = await page.evaluate(snapshotInPage);
    if (t.topics.length) topics = t.topics;
    if (t.errorShown) snap.errorShown = true;
  }

  // Screenshot: the Problems tab when there are problems, else the topics.
  let screenshot = null;
  if (args.screenshot) {
    if (problems.length > 0) await page.evaluate(clickTabInPage, "Problems");
    await new Promise((r) => setTimeout(r, 500));
    screenshot = path.resolve(args.screenshot);
    fs.mkdirSync(path.dirname(screenshot), { recursive: true });
    await page.screenshot({ path: screenshot, type: "png" });
    log(`screenshot ${screenshot}`);
  }

  if (process.env.GAZE_CHECK_DUMP) {
    // for debugging this script: the page's DOM as it was at the end
    fs.writeFileSync(process.env.GAZE_CHECK_DUMP, await page.content());
  }

  // Verdict.
  if (uiUp) {
    for (const p of problems) reasons.push(`Studio lists a problem: ${p}`);
    if (snap.errorShown) reasons.push('the Topics tab says "An error occurred" (the player failed)');
    // A live connection has no end (Studio shows no end time field for it).
    const times = liveUrl
      ? [["start time", snap.start], ["duration", snap.duration]]
      : [["start time", snap.start], ["end time", snap.end], ["duration", snap.duration]];
    for (const [name, f] of times) {
      if (!shown(f)) reasons.push(`Studio shows no ${name} (${f.present ? JSON.stringify(f.value) : "field missing"})`);
    }
    if (topics.length === 0) reasons.push("Studio lists no topics");
  }
  let missingTopics = [];
  if (expectedTopics) {
    const listed = new Set(topics.map((t) => t.topic));
    missingTopics = expectedTopics.filter((t) => !listed.has(t));
    if (missingTopics.length) reasons.push(`Studio does not list ${missingTopics.length} recorded topics: ${missingTopics.join(", ")}`);
  }
  const ok = uiUp && reasons.length === 0;
  const result = {
    file: file ?? liveUrl,
    live: liveUrl !== undefined,
    ok,
    reasons,
    studio: versionOf("@foxglove/studio-base"),
    chromium: (await browser.version().catch(() => null)) ?? null,
    url: pageUrl,
    layout: args.layout ? path.resolve(args.layout) : null,
    problems,
    startTime: snap.start.value,
    endTime: snap.end.value,
    duration: snap.duration.value,
    source: snap.source.value,
    atLoad,
    topics,
    expectedTopics: expectedTopics ?? null,
    missingTopics,
    screenshot,
    seconds: elapsed(),
    http: httpStats,
    pageErrors: pageErrors.slice(0, 20),
    consoleErrors: consoleLines.filter((l) => l.startsWith("error")).slice(0, 20),
    consoleWarnings: consoleLines.filter((l) => !l.startsWith("error")).length,
    failedRequests: failedRequests.slice(0, 20),
  };
  if (args.json) {
    process.stdout.write(`${toJson(result)}\n`);
  } else {
    const out = [];
    out.push(`${file ?? liveUrl} in Foxglove Studio ${result.studio} (${result.chromium})`);
    out.push(`  source:     ${result.source ?? "-"}`);
    out.push(`  start time: ${result.startTime ?? "-"}`);
    out.push(`  end time:   ${result.endTime ?? "-"}`);
    out.push(`  duration:   ${result.duration ?? "-"}`);
    out.push(`  topics (${topics.length}):`);
    for (const t of topics) out.push(`    ${t.topic.padEnd(24)} ${String(t.schema ?? "").padEnd(28)} ${t.count}`);
    if (atLoad && (atLoad.startTime !== result.startTime || atLoad.topics.length !== topics.length)) {
      out.push(
        `  when it had loaded (${atLoad.seconds} s), before it changed: start ${atLoad.startTime}, end ${atLoad.endTime}, ` +
          `duration ${atLoad.duration}, ${atLoad.topics.length} topics (${atLoad.topics.join(", ")}), ${atLoad.problems} problems`,
      );
    }
    out.push(`  problems (${problems.length}):`);
    for (const p of problems) out.push(`    - ${p}`);
    out.push(`  http: ${httpStats.requests} requests, ${httpStats.rangeRequests} range requests on the file, ${httpStats.dataBytes} bytes of it sent`);
    if (screenshot) out.push(`  screenshot: ${screenshot}`);
    out.push(ok ? `OK (${result.seconds} s)` : `FAILED (${result.seconds} s):`);
    for (const r of reasons) out.push(`  - ${r}`);
    process.stdout.write(`${out.join("\n")}\n`);
  }
  return uiUp ? (ok ? 0 : 1) : 2;
}

let code = 2;
try {
  code = await main();
} catch (error) {
  process.stderr.write(`studio-check: ${error.stack ?? error}\n`);
  code = 2;
} finally {
  await cleanup();
}
process.exit(code);
