// A Foxglove WebSocket client for `gaze run --live` (issue 13): connects with Foxglove's own
// client library (@foxglove/ws-protocol over the `ws` package, subprotocol foxglove.sdk.v1,
// which the foxglove crate's server requires; the library's default, foxglove.websocket.v1,
// is refused), waits for the topics to be advertised, subscribes to them and counts what
// arrives.
//
//   node live-check.mjs --url ws://127.0.0.1:PORT --topics /a,/b [--seconds S] [--skip S]
//        [--stall] [--connect-timeout S] [--keep N]
//
// Prints one JSON document on stdout: the server's name, every advertised channel (topic,
// encoding, schema name and encoding), and per subscribed topic the messages received in the
// measuring window (which starts --skip seconds after the first message of any topic and
// lasts --seconds), their rate by the wall clock and by their log times, and the first
// --keep payloads (hex) with their log times. With --stall it subscribes and then never
// reads again (the socket is paused): a client that has gone away without saying so; it
// prints the document after --seconds, or when it gets SIGTERM.
//
// Exit 0 when every topic was advertised (and, without --stall, received), 1 otherwise, 2
// on bad arguments or a connection that never opened.
import { fail, load, toJson } from "./lib.mjs";

const args = process.argv.slice(2);
const options = { seconds: 6, skip: 1, stall: false, connectTimeout: 30, keep: 0 };
for (let i = 0; i < args.length; i++) {
  const value = () => {
    if (i + 1 >= args.length) fail(`${args[i]} needs a value`);
    return args[++i];
  };
  switch (args[i]) {
    case "--url": options.url = value(); break;
    case "--topics": options.topics = value().split(",").filter((t) => t.length > 0); break;
    case "--seconds": options.seconds = Number(value()); break;
    case "--skip": options.skip = Number(value()); break;
    case "--connect-timeout": options.connectTimeout = Number(value()); break;
    case "--keep": options.keep = Number(value()); break;
    case "--stall": options.stall = true; break;
    default: fail(`unknown argument ${args[i]}`);
  }
}
if (!options.url || !options.topics?.length) {
  fail("usage: live-check.mjs --url ws://HOST:PORT --topics /a,/b [--seconds S] [--skip S] [--stall]");
}
for (const key of ["seconds", "skip", "connectTimeout", "keep"]) {
  if (!Number.isFinite(options[key]) || options[key] < 0) fail(`--${key}: not a number ≥ 0`);
}

const WebSocket = load("ws");
const { FoxgloveClient } = load("@foxglove/ws-protocol");
const SUBPROTOCOL = "foxglove.sdk.v1";

const channels = new Map(); // id → channel
const subscriptions = new Map(); // subscription id → per-topic tally
const tallies = new Map(); // topic → tally
let serverName;
let firstMessageMs;
let windowStartMs;
let windowEndMs;
let closed;
let finished = false;

function tally(topic) {
  let t = tallies.get(topic);
  if (!t) {
    t = { topic, total: 0, count: 0, firstLogNs: null, lastLogNs: null, kept: [] };
    tallies.set(topic, t);
  }
  return t;
}

function finish(code) {
  if (finished) return;
  finished = true;
  const topics = {};
  const seconds = options.seconds;
  let missing = [];
  for (const topic of options.topics) {
    const t = tallies.get(topic);
    const advertised = [...channels.values()].some((c) => c.topic === topic);
    if (!advertised) missing.push(topic);
    if (!t) {
      topics[topic] = { advertised, subscribed: false, total: 0, count: 0 };
      continue;
    }
    const logSpanS =
      t.firstLogNs !== null && t.lastLogNs !== null && t.count > 1
        ? Number(t.lastLogNs - t.firstLogNs) / 1e9
        : null;
    topics[topic] = {
      advertised,
      subscribed: true,
      total: t.total,
      count: t.count,
      wall_rate_hz: t.count / seconds,
      log_rate_hz: logSpanS ? (t.count - 1) / logSpanS : null,
      kept: t.kept,
    };
    if (!options.stall && t.count === 0) missing.push(topic);
  }
  const doc = {
    url: options.url,
    subprotocol: SUBPROTOCOL,
    server: serverName ?? null,
    stall: options.stall,
    window_s: seconds,
    closed_by_server: closed ?? null,
    channels: [...channels.values()].map((c) => ({
      id: c.id,
      topic: c.topic,
      encoding: c.encoding,
      schema_name: c.schemaName,
      schema_encoding: c.schemaEncoding ?? null,
    })),
    topics,
    missing,
  };
  // A pipe's write is asynchronous: exit once it is out.
  process.stdout.write(toJson(doc) + "\n", () => process.exit(code ?? (missing.length > 0 ? 1 : 0)));
}

process.on("SIGTERM", () => finish());
const ws = new WebSocket(options.url, [SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const connectTimer = setTimeout(() => {
  process.stderr.write(`live-check.mjs: ${options.url}: no connection in ${options.connectTimeout} s\n`);
  process.exit(2);
}, options.connectTimeout * 1000);

client.on("open", () => clearTimeout(connectTimer));
client.on("error", (error) => {
  process.stderr.write(`live-check.mjs: ${options.url}: ${error?.message ?? error}\n`);
  if (!serverName) process.exit(2);
});
client.on("serverInfo", (info) => {
  serverName = info.name;
});
client.on("close", (event) => {
  closed = { code: event?.code ?? null, reason: String(event?.reason ?? "") };
  finish();
});
client.on("advertise", (advertised) => {
  for (const channel of advertised) {
    channels.set(channel.id, channel);
    if (options.topics.includes(channel.topic) && ![...subscriptions.values()].some((t) => t.topic === channel.topic)) {
      subscriptions.set(client.subscribe(channel.id), tally(channel.topic));
    }
  }
  if (options.stall && options.topics.every((topic) => tallies.has(topic))) {
    // Subscribed to all: never read again. The server's writes back up into its outbox.
    setImmediate(() => ws._socket?.pause());
    setTimeout(() => finish(), options.seconds * 1000);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const t = subscriptions.get(subscriptionId);
  if (!t) return;
  const now = performance.now();
  t.total += 1;
  if (firstMessageMs === undefined) {
    firstMessageMs = now;
    windowStartMs = now + options.skip * 1000;
    windowEndMs = windowStartMs + options.seconds * 1000;
    setTimeout(() => finish(), windowEndMs - now + 10);
  }
  if (now < windowStartMs || now >= windowEndMs) return;
  t.count += 1;
  if (t.firstLogNs === null) t.firstLogNs = timestamp;
  t.lastLogNs = timestamp;
  if (t.kept.length < options.keep) {
    const bytes = Buffer.from(data.buffer, data.byteOffset, data.byteLength);
    t.kept.push({ log_time_ns: timestamp, data_hex: bytes.toString("hex") });
  }
});
