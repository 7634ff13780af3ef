#!/usr/bin/env node
// mcap-check.mjs FILE.mcap [--json] [--max-errors N]
//
// An independent reader of a gaze recording built from Foxglove's own JS libraries
// (installed by scripts/foxglove-packages.sh; see README.md beside this file):
//  - reads the file with @mcap/core's McapIndexedReader (zstd/lz4/bz2 through @mcap/support's
//    decompress handlers) and with its McapStreamReader, and compares the message counts per
//    channel between the two and against the summary's Statistics record;
//  - decodes every message: `json` → JSON.parse, validated with ajv (draft-07, strict off)
//    against the channel's `jsonschema` schema; `protobuf` → protobufjs Root built from the
//    schema's FileDescriptorSet, decoded as the schema's name; other encodings are counted
//    as "not checked";
//  - runs each jsonschema through Foxglove Studio 1.48's own parseJsonSchema (cut out of the
//    installed @foxglove/studio-base bundle), and replays the rest of Studio 1.48's channel
//    parsing (parseChannel) and its chunk rule ("Chunks without message indexes are not
//    currently supported"), giving the problems Studio would list;
//  - reports chunks without messages and chunks without message indexes.
// Exit 0 when nothing is wrong, 1 on any error, 2 on a usage or set-up error.
import fs from "node:fs";
import path from "node:path";

import { fail, load, loadStudioParseJsonSchema, toJson, versionOf } from "./lib.mjs";

const USAGE = "usage: mcap-check.mjs FILE.mcap [--json] [--max-errors N]";

function parseArgs(argv) {
  const args = { file: undefined, json: false, maxErrors: 5 };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    if (a === "--json") {
      args.json = true;
    } else if (a === "--max-errors") {
      args.maxErrors = Number(argv[++i]);
      if (!Number.isInteger(args.maxErrors) || args.maxErrors < 0) {
        fail(`--max-errors needs a whole number\n${USAGE}`);
      }
    } else if (a === "-h" || a === "--help") {
      process.stdout.write(`${USAGE}\n`);
      process.exit(0);
    } else if (a.startsWith("-")) {
      fail(`unknown option ${a}\n${USAGE}`);
    } else if (args.file == undefined) {
      args.file = a;
    } else {
      fail(`one file only\n${USAGE}`);
    }
  }
  if (args.file == undefined) {
    fail(USAGE);
  }
  return args;
}

const args = parseArgs(process.argv.slice(2));
const { McapIndexedReader, McapStreamReader } = load("@mcap/core");
const { loadDecompressHandlers } = load("@mcap/support");
const protobuf = load("protobufjs");
const descriptor = load("protobufjs/ext/descriptor");
const AjvModule = load("ajv");
const Ajv2019Module = load("ajv/dist/2019");
const Ajv2020Module = load("ajv/dist/2020");

const textDecoder = new TextDecoder();
const globalErrors = [];
const warnings = [];

function ns(t) {
  return t == undefined ? undefined : Number(t) / 1e9;
}

// ---------------------------------------------------------------- file access
class FileReadable {
  constructor(fd, size) {
    this.fd = fd;
    this.fileSize = size;
  }
  async size() {
    return BigInt(this.fileSize);
  }
  async read(offset, size) {
    const n = Number(size);
    const buf = Buffer.allocUnsafe(n);
    let done = 0;
    while (done < n) {
      const { bytesRead } = await this.fd.read(buf, done, n - done, Number(offset) + done);
      if (bytesRead === 0) {
        throw new Error(`read of ${n} bytes at ${offset} ran past the end of the file`);
      }
      done += bytesRead;
    }
    return new Uint8Array(buf.buffer, buf.byteOffset, n);
  }
}

// ---------------------------------------------------------------- decoders
function ajvFor(schema) {
  const meta = typeof schema.$schema === "string" ? schema.$schema : "";
  const opts = { strict: false, allErrors: true, logger: false, validateFormats: false };
  if (meta.includes("2020-12")) {
    return new (Ajv2020Module.default ?? Ajv2020Module)(opts);
  }
  if (meta.includes("2019-09")) {
    return new (Ajv2019Module.default ?? Ajv2019Module)(opts);
  }
  return new (AjvModule.default ?? AjvModule)(opts);
}

function ajvErrorText(errors) {
  return (errors ?? [])
    .slice(0, 3)
    .map((e) => `${e.instancePath || "/"} ${e.message}${e.params ? ` ${JSON.stringify(e.params)}` : ""}`)
    .join("; ");
}

/**
 * Studio 1.48's parseChannel (mcap-support/src/parseChannel.ts) for the encodings gaze
 * writes, with its own parseJsonSchema. Throws the message Studio would show after
 * "Error in topic T (channel N): ".
 */
function studioParseChannel(channel, schema, parseJsonSchema) {
  if (channel.messageEncoding === "json") {
    if (schema != undefined && schema.encoding !== "jsonschema") {
      throw new Error(
        `Message encoding ${channel.messageEncoding} with schema encoding '${schema.encoding}' is not supported (expected jsonschema or no schema)`,
      );
    }
    let postprocess = (v) => v;
    if (schema != undefined && schema.data.length > 0) {
      const parsed = JSON.parse(textDecoder.decode(schema.data));
      if (typeof parsed !== "object") {
        throw new Error(`Invalid schema, expected JSON object, got ${typeof parsed}`);
      }
      postprocess = parseJsonSchema(parsed, schema.name).postprocessValue;
    }
    return { deserialize: (data) => postprocess(JSON.parse(textDecoder.decode(data))) };
  }
  if (channel.messageEncoding === "protobuf") {
    if (schema?.encoding !== "protobuf") {
      throw new Error(
        `Message encoding ${channel.messageEncoding} with ${schema == undefined ? "no encoding" : `schema encoding '${schema.encoding}'`} is not supported (expected protobuf)`,
      );
    }
    const set = descriptor.FileDescriptorSet.decode(schema.data);
    for (const file of set.file) {
      if (file.package === "google.protobuf") {
        for (const message of file.messageType ?? []) {
          if (message.name === "Timestamp" || message.name === "Duration") {
            for (const field of message.field ?? []) {
              if (field.name === "seconds") field.name = "sec";
              else if (field.name === "nanos") field.name = "nsec";
            }
          }
        }
      }
    }
    const root = protobuf.Root.fromDescriptor(set);
    root.resolveAll();
    const type = root.lookupType(schema.name);
    if (type.fullName.replace(/^\./, "") !== schema.name) {
      throw new Error(
        `Protobuf schema does not contain an entry for '${schema.name}'. The schema name should be fully-qualified, e.g. '${type.fullName.replace(/^\./, "")}'.`,
      );
    }
    return {
      deserialize: (data) =>
        type.toObject(type.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength)), {
          defaults: true,
        }),
    };
  }
  if (["ros1", "cdr", "flatbuffer"].includes(channel.messageEncoding)) {
    return undefined; // Studio supports these; this checker does not replay them
  }
  throw new Error(`Unsupported encoding ${channel.messageEncoding}`);
}

/**
 * Everything Studio's parseJsonSchema rejects in a schema, not only the first: after each
 * rejection the offending property is taken out of a copy of the schema and the function is
 * run again. Returns the messages in the order Studio would meet them.
 */
function allStudioRejections(parseJsonSchema, jsonSchema, rootName) {
  const schema = structuredClone(jsonSchema);
  const found = [];
  for (let round = 0; round < 200; round++) {
    try {
      parseJsonSchema(schema, rootName);
      return found;
    } catch (error) {
      const message = String(error?.message ?? error);
      found.push(message);
      let keyPath;
      let m = /^Expected "type": "object" for schema (\S+), got/.exec(message);
      if (m) {
        if (m[1] === rootName || !m[1].startsWith(`${rootName}.`)) return found;
        keyPath = m[1].slice(rootName.length + 1).split(".");
      } else if ((m = /^Unsupported type for (\S+): oneOf/.exec(message))) {
        keyPath = m[1].split(".");
      } else if ((m = /(?:for array item|for|in) (\S+)$/.exec(message))) {
        keyPath = m[1].split(".");
      } else {
        return found; // e.g. an object without "properties": cannot go on
      }
      let node = schema;
      for (const key of keyPath.slice(0, -1)) {
        node = node?.properties?.[key];
        if (node?.type === "array") node = node.items;
      }
      if (!node?.properties || !(keyPath.at(-1) in node.properties)) return found;
      delete node.properties[keyPath.at(-1)];
    }
  }
  return found;
}

/** Our own, independent decoder for a channel: { kind, decode(data) → error text | undefined }. */
function independentDecoder(channel, schema) {
  if (channel.messageEncoding === "json") {
    if (schema == undefined || channel.schemaId === 0) {
      return {
        kind: "json (no schema: parsed only)",
        decode: (data) => {
          JSON.parse(textDecoder.decode(data));
        },
      };
    }
    if (schema.encoding !== "jsonschema") {
      throw new Error(`json channel with schema encoding '${schema.encoding}' (expected jsonschema)`);
    }
    let jsonSchema;
    try {
      jsonSchema = JSON.parse(textDecoder.decode(schema.data));
    } catch (error) {
      throw new Error(`schema ${schema.name} is not JSON: ${error.message}`);
    }
    let validate;
    try {
      validate = ajvFor(jsonSchema).compile(jsonSchema);
    } catch (error) {
      throw new Error(`schema ${schema.name} does not compile with ajv: ${error.message}`);
    }
    return {
      kind: "jsonschema (ajv)",
      decode: (data) => {
        let value;
        try {
          value = JSON.parse(textDecoder.decode(data));
        } catch (error) {
          return `not JSON: ${error.message}`;
        }
        if (!validate(value)) {
          return `does not match ${schema.name}: ${ajvErrorText(validate.errors)}`;
        }
        return undefined;
      },
    };
  }
  if (channel.messageEncoding === "protobuf") {
    if (schema?.encoding !== "protobuf") {
      throw new Error(`protobuf channel with schema encoding '${schema?.encoding}' (expected protobuf)`);
    }
    let type;
    try {
      const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
      root.resolveAll();
      type = root.lookupType(schema.name);
    } catch (error) {
      throw new Error(`schema ${schema.name}: FileDescriptorSet does not load: ${error.message}`);
    }
    return {
      kind: "protobuf (protobufjs)",
      decode: (data) => {
        try {
          const message = type.decode(data);
          const problem = type.verify(message);
          return problem ? `decoded but does not verify: ${problem}` : undefined;
        } catch (error) {
          return `does not decode as ${schema.name}: ${error.message}`;
        }
      },
    };
  }
  return undefined;
}

// ---------------------------------------------------------------- main
async function main() {
  const file = path.resolve(args.file);
  if (!fs.existsSync(file)) {
    fail(`no such file: ${file}`);
  }
  const fileSize = fs.statSync(file).size;
  const decompressHandlers = await loadDecompressHandlers();
  const fd = await fs.promises.open(file, "r");

  // ---- indexed reader
  let indexed;
  try {
    indexed = await McapIndexedReader.Initialize({
      readable: new FileReadable(fd, fileSize),
      decompressHandlers,
    });
  } catch (error) {
    globalErrors.push(`indexed reader: cannot open: ${error.message}`);
  }

  // ---- stream reader (counts, channels, per-chunk contents)
  const stream = {
    channels: new Map(),
    schemas: new Map(),
    counts: new Map(),
    chunks: [],
    statistics: undefined,
    records: 0,
    done: false,
    error: undefined,
  };
  {
    const reader = new McapStreamReader({ includeChunks: true, decompressHandlers, validateCrcs: true });
    let chunk; // the chunk whose contents are being read
    let last; // the chunk whose message indexes may follow
    const handle = (record) => {
      stream.records++;
      switch (record.type) {
        case "Chunk":
          chunk = {
            messageStartTime: record.messageStartTime,
            messageEndTime: record.messageEndTime,
            compression: record.compression,
            uncompressedSize: record.uncompressedSize,
            messages: 0,
            byChannel: new Map(),
            indexRecords: 0,
            indexedMessages: 0,
            otherRecords: {},
          };
          stream.chunks.push(chunk);
          last = chunk;
          return;
        case "Schema":
          stream.schemas.set(record.id, record);
          if (chunk) chunk.otherRecords.Schema = (chunk.otherRecords.Schema ?? 0) + 1;
          return;
        case "Channel":
          stream.channels.set(record.id, record);
          if (chunk) chunk.otherRecords.Channel = (chunk.otherRecords.Channel ?? 0) + 1;
          return;
        case "Message":
          stream.counts.set(record.channelId, (stream.counts.get(record.channelId) ?? 0) + 1);
          if (chunk) {
            chunk.messages++;
            chunk.byChannel.set(record.channelId, (chunk.byChannel.get(record.channelId) ?? 0) + 1);
          }
          return;
        case "MessageIndex":
          chunk = undefined;
          if (last) {
            last.indexRecords++;
            last.indexedMessages += record.records.length;
          }
          return;
        case "Statistics":
          stream.statistics = record;
          chunk = undefined;
          last = undefined;
          return;
        default:
          chunk = undefined;
          last = undefined;
      }
    };
    try {
      for await (const data of fs.createReadStream(file, { highWaterMark: 4 << 20 })) {
        reader.append(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
        for (let record; (record = reader.nextRecord()); ) {
          handle(record);
        }
      }
      stream.done = reader.done();
      if (!stream.done) {
        stream.error = `stream reader: the file ends before a complete footer (${reader.bytesRemaining()} bytes unparsed)`;
      }
    } catch (error) {
      stream.error = `stream reader: ${error.message}`;
    }
    if (stream.error) {
      globalErrors.push(stream.error);
    }
  }

  // ---- channels (from the summary if the indexed reader opened, else from the stream)
  const channelsById = indexed?.channelsById ?? stream.channels;
  const schemasById = indexed?.schemasById ?? stream.schemas;
  for (const id of stream.channels.keys()) {
    if (indexed && !indexed.channelsById.has(id)) {
      globalErrors.push(`channel ${id} (${stream.channels.get(id).topic}) is in the data but not in the summary`);
    }
  }

  // ---- Studio 1.48's parseJsonSchema
  let studioParse;
  let studioParseSource;
  try {
    ({ parseJsonSchema: studioParse, source: studioParseSource } = loadStudioParseJsonSchema());
  } catch (error) {
    globalErrors.push(`cannot load Studio's parseJsonSchema: ${error.message}`);
  }

  const channels = new Map();
  const studioProblems = [];
  for (const channel of [...channelsById.values()].sort((a, b) => a.id - b.id)) {
    const schema = schemasById.get(channel.schemaId);
    const entry = {
      id: channel.id,
      topic: channel.topic,
      messageEncoding: channel.messageEncoding,
      schema: schema ? { id: schema.id, name: schema.name, encoding: schema.encoding } : null,
      counts: {
        indexed: indexed ? 0 : null,
        stream: stream.counts.get(channel.id) ?? 0,
        statistics:
          indexed?.statistics?.channelMessageCounts.get(channel.id) != undefined
            ? Number(indexed.statistics.channelMessageCounts.get(channel.id))
            : null,
      },
      check: "not checked",
      checked: 0,
      notChecked: 0,
      errorCount: 0,
      errors: [],
      studio: { ok: true, problem: null, rejects: [] },
    };
    channels.set(channel.id, entry);
    const err = (text) => {
      entry.errorCount++;
      if (entry.errors.length < args.maxErrors) entry.errors.push(text);
    };
    if (channel.schemaId !== 0 && schema == undefined) {
      err(`missing schema ${channel.schemaId}`);
      entry.studio = {
        ok: false,
        problem: `Missing schema info for schema id ${channel.schemaId} (channel ${channel.id}, topic ${channel.topic})`,
      };
      studioProblems.push(entry.studio.problem);
      continue;
    }
    try {
      entry.decoder = independentDecoder(channel, schema);
      if (entry.decoder) entry.check = entry.decoder.kind;
      else entry.check = `not checked (${channel.messageEncoding} encoding, ${schema?.encoding ?? "no"} schema)`;
    } catch (error) {
      err(error.message);
      entry.check = "schema unusable";
    }
    if (studioParse) {
      try {
        entry.studioParsed = studioParseChannel(channel, schema, studioParse);
      } catch (error) {
        entry.studio = {
          ok: false,
          problem: `Error in topic ${channel.topic} (channel ${channel.id}): ${error.message}`,
          rejects: [],
        };
        studioProblems.push(entry.studio.problem);
        if (channel.messageEncoding === "json" && schema?.encoding === "jsonschema") {
          try {
            entry.studio.rejects = allStudioRejections(
              studioParse,
              JSON.parse(textDecoder.decode(schema.data)),
              schema.name,
            );
          } catch {}
        }
      }
    }
  }

  // ---- every message through the indexed reader
  let studioDecodeProblems = 0;
  if (indexed) {
    try {
      for await (const message of indexed.readMessages({ validateCrcs: true })) {
        const entry = channels.get(message.channelId);
        if (!entry) {
          globalErrors.push(`message on channel ${message.channelId}, which the summary does not list`);
          continue;
        }
        entry.counts.indexed++;
        if (entry.decoder) {
          const problem = entry.decoder.decode(message.data);
          entry.checked++;
          if (problem) {
            entry.errorCount++;
            if (entry.errors.length < args.maxErrors) {
              entry.errors.push(`message at ${ns(message.logTime)} s (seq ${message.sequence}): ${problem}`);
            }
          }
        } else {
          entry.notChecked++;
        }
        if (entry.studioParsed) {
          try {
            entry.studioParsed.deserialize(message.data);
          } catch (error) {
            // Studio lists this as "Error decoding message on TOPIC" while playing
            if (studioDecodeProblems++ < args.maxErrors) {
              studioProblems.push(`Error decoding message on ${entry.topic} (${error.message})`);
            }
            entry.studio.ok = false;
          }
        }
      }
    } catch (error) {
      globalErrors.push(`indexed reader: readMessages failed: ${error.message}`);
    }
  }

  // ---- counts
  for (const entry of channels.values()) {
    const { indexed: a, stream: b, statistics: c } = entry.counts;
    if (a != null && a !== b) {
      entry.errorCount++;
      entry.errors.unshift(`indexed reader read ${a} messages, stream reader ${b}`);
    }
    if (c != null && c !== b) {
      entry.errorCount++;
      entry.errors.unshift(`statistics say ${c} messages, stream reader read ${b}`);
    }
    if (indexed?.statistics && c == null) {
      entry.errorCount++;
      entry.errors.unshift(`statistics have no count for this channel`);
    }
    if (!indexed && entry.decoder) {
      // no index: nothing was decoded above
      entry.check += " (not run: no index)";
    }
  }
  const stats = indexed?.statistics;
  const streamTotal = [...stream.counts.values()].reduce((s, n) => s + n, 0);
  if (stats) {
    if (Number(stats.messageCount) !== streamTotal) {
      globalErrors.push(`statistics say ${stats.messageCount} messages, the stream holds ${streamTotal}`);
    }
    if (Number(stats.chunkCount) !== stream.chunks.length) {
      globalErrors.push(`statistics say ${stats.chunkCount} chunks, the stream holds ${stream.chunks.length}`);
    }
    if (stats.channelCount !== channelsById.size) {
      globalErrors.push(`statistics say ${stats.channelCount} channels, the summary lists ${channelsById.size}`);
    }
  } else if (indexed) {
    globalErrors.push("the summary has no Statistics record");
  }

  // ---- chunks
  const chunkIndexes = indexed ? [...indexed.chunkIndexes].sort((a, b) => (a.chunkStartOffset < b.chunkStartOffset ? -1 : 1)) : [];
  const chunkReport = {
    inData: stream.chunks.length,
    indexed: chunkIndexes.length,
    withoutMessages: [],
    withoutMessageIndexes: [],
    indexMismatches: [],
  };
  if (indexed && chunkIndexes.length !== stream.chunks.length) {
    globalErrors.push(`${chunkIndexes.length} chunk indexes for ${stream.chunks.length} chunks in the data`);
  }
  const dataRange = { start: undefined, end: undefined };
  for (let i = 0; i < Math.max(chunkIndexes.length, stream.chunks.length); i++) {
    const ci = chunkIndexes[i];
    const sc = stream.chunks[i];
    const where = ci ? `chunk ${i} at offset ${ci.chunkStartOffset}` : `chunk ${i}`;
    const times = sc ?? ci;
    const desc = {
      chunk: i,
      offset: ci ? Number(ci.chunkStartOffset) : null,
      messageStartTime: times ? ns(times.messageStartTime) : null,
      messageEndTime: times ? ns(times.messageEndTime) : null,
      messages: sc ? sc.messages : null,
      messageIndexLength: ci ? Number(ci.messageIndexLength) : null,
      compression: (ci ?? sc)?.compression ?? null,
      uncompressedSize: ci ? Number(ci.uncompressedSize) : sc ? Number(sc.uncompressedSize) : null,
      holds: sc ? sc.otherRecords : null,
    };
    if (sc && sc.messages === 0) chunkReport.withoutMessages.push(desc);
    if ((ci && ci.messageIndexLength === 0n) || (!ci && sc && sc.indexRecords === 0)) {
      chunkReport.withoutMessageIndexes.push(desc);
    }
    if (ci && sc) {
      if (ci.messageStartTime !== sc.messageStartTime || ci.messageEndTime !== sc.messageEndTime) {
        chunkReport.indexMismatches.push(`${where}: index says ${ns(ci.messageStartTime)}–${ns(ci.messageEndTime)} s, chunk says ${ns(sc.messageStartTime)}–${ns(sc.messageEndTime)} s`);
      }
      if (sc.messages > 0 && sc.indexedMessages !== sc.messages) {
        chunkReport.indexMismatches.push(`${where}: ${sc.messages} messages, ${sc.indexedMessages} in its message indexes`);
      }
      if (ci.messageIndexOffsets.size !== sc.byChannel.size) {
        chunkReport.indexMismatches.push(`${where}: messages on ${sc.byChannel.size} channels, index offsets for ${ci.messageIndexOffsets.size}`);
      }
    }
    if (ci) {
      if (dataRange.start == undefined || ci.messageStartTime < dataRange.start) dataRange.start = ci.messageStartTime;
      if (dataRange.end == undefined || ci.messageEndTime > dataRange.end) dataRange.end = ci.messageEndTime;
    }
  }
  for (const m of chunkReport.indexMismatches.slice(0, args.maxErrors)) globalErrors.push(m);
  if (chunkReport.indexMismatches.length > args.maxErrors) {
    globalErrors.push(`… ${chunkReport.indexMismatches.length - args.maxErrors} more chunk index mismatches`);
  }
  for (const c of chunkReport.withoutMessageIndexes.slice(0, args.maxErrors)) {
    const holds = Object.entries(c.holds ?? {}).map(([k, n]) => `${n} ${k}`).join(", ");
    globalErrors.push(
      `chunk ${c.chunk} at offset ${c.offset} has no message indexes (${c.messages} messages${holds ? `, ${holds} records` : ""}, ` +
        `${c.uncompressedSize} bytes uncompressed, ${c.compression || "uncompressed"}, message times ${c.messageStartTime}–${c.messageEndTime} s)`,
    );
  }
  if (chunkReport.withoutMessageIndexes.length > args.maxErrors) {
    globalErrors.push(`… ${chunkReport.withoutMessageIndexes.length - args.maxErrors} more chunks without message indexes`);
  }
  if (chunkReport.withoutMessages.length > 0) {
    warnings.push(`${chunkReport.withoutMessages.length} chunks without messages (first: chunk ${chunkReport.withoutMessages[0].chunk} at offset ${chunkReport.withoutMessages[0].offset})`);
  }
  // Studio 1.48 bundles @mcap/core 1.2.1, whose ChunkCursor throws for every chunk index with
  // messageIndexLength 0 that overlaps the range being read — even an empty one.
  if (chunkReport.withoutMessageIndexes.length > 0) {
    studioProblems.push("Chunks without message indexes are not currently supported");
  }

  await fd.close();

  const channelList = [...channels.values()].map(({ decoder, studioParsed, ...rest }) => rest);
  const totalErrors =
    globalErrors.length + channelList.reduce((s, c) => s + c.errorCount, 0) + studioProblems.length;
  const result = {
    file,
    bytes: fileSize,
    ok: totalErrors === 0,
    totalErrors,
    versions: {
      "@mcap/core": versionOf("@mcap/core"),
      "@mcap/support": versionOf("@mcap/support"),
      protobufjs: versionOf("protobufjs"),
      ajv: versionOf("ajv"),
      "@foxglove/studio-base": versionOf("@foxglove/studio-base"),
    },
    profile: indexed?.header.profile ?? null,
    summary: {
      indexed: indexed != undefined,
      messages: stats ? Number(stats.messageCount) : null,
      messagesInData: streamTotal,
      channels: channelsById.size,
      schemas: schemasById.size,
      chunks: stream.chunks.length,
      messageStartTime: stats ? ns(stats.messageStartTime) : null,
      messageEndTime: stats ? ns(stats.messageEndTime) : null,
      studioStartTime: ns(dataRange.start) ?? null,
      studioEndTime: ns(dataRange.end) ?? null,
    },
    channels: channelList,
    chunks: {
      inData: chunkReport.inData,
      indexed: chunkReport.indexed,
      withoutMessages: chunkReport.withoutMessages.length,
      withoutMessageIndexes: chunkReport.withoutMessageIndexes.length,
      firstWithoutMessages: chunkReport.withoutMessages.slice(0, args.maxErrors),
      firstWithoutMessageIndexes: chunkReport.withoutMessageIndexes.slice(0, args.maxErrors),
      indexMismatches: chunkReport.indexMismatches.length,
    },
    studio148: {
      parseJsonSchema: studioParseSource ?? null,
      problems: studioProblems,
    },
    errors: globalErrors,
    warnings,
  };

  if (args.json) {
    process.stdout.write(`${toJson(result)}\n`);
  } else {
    printTable(result);
  }
  process.exit(result.ok ? 0 : 1);
}

function printTable(r) {
  const out = [];
  out.push(`${r.file} (${r.bytes} bytes, profile ${JSON.stringify(r.profile)})`);
  out.push(
    `summary: ${r.summary.messages ?? "?"} messages (${r.summary.messagesInData} in the data), ${r.summary.channels} channels, ${r.summary.schemas} schemas, ${r.summary.chunks} chunks; ` +
      `${r.summary.messageStartTime ?? "?"} → ${r.summary.messageEndTime ?? "?"} s (Studio's range from the chunk indexes: ${r.summary.studioStartTime ?? "?"} → ${r.summary.studioEndTime ?? "?"} s)`,
  );
  out.push("");
  const schemaText = (c) => (c.schema ? `${c.schema.name} (${c.schema.encoding})` : "-");
  const tw = Math.max(5, ...r.channels.map((c) => c.topic.length));
  const sw = Math.max(6, ...r.channels.map((c) => schemaText(c).length));
  out.push(`  id ${"topic".padEnd(tw)} encoding  ${"schema".padEnd(sw)} indexed  stream   stats  check                    errors`);
  for (const c of r.channels) {
    out.push(
      `${String(c.id).padStart(4)} ${c.topic.padEnd(tw)} ${c.messageEncoding.padEnd(9)} ${schemaText(c).padEnd(sw)} ` +
        `${String(c.counts.indexed ?? "-").padStart(7)} ${String(c.counts.stream).padStart(7)} ${String(c.counts.statistics ?? "-").padStart(7)}  ${c.check.padEnd(24)} ${c.errorCount}`,
    );
    for (const e of c.errors) out.push(`       ! ${e}`);
    if (!c.studio.ok && c.studio.problem) out.push(`       ! Studio 1.48: ${c.studio.problem}`);
    if (c.studio.rejects.length > 1) {
      out.push(`         (its parseJsonSchema rejects ${c.studio.rejects.length} things in ${c.schema.name}, one at a time:)`);
      for (const x of c.studio.rejects) out.push(`           - ${x}`);
    }
  }
  out.push("");
  out.push(
    `chunks: ${r.chunks.inData} in the data, ${r.chunks.indexed} indexed, ${r.chunks.withoutMessages} without messages, ${r.chunks.withoutMessageIndexes} without message indexes, ${r.chunks.indexMismatches} index mismatches`,
  );
  out.push(`Studio 1.48 would list ${r.studio148.problems.length} problems (parseJsonSchema from ${r.studio148.parseJsonSchema}):`);
  for (const p of r.studio148.problems) out.push(`  - ${p}`);
  for (const e of r.errors) out.push(`error: ${e}`);
  for (const w of r.warnings) out.push(`warning: ${w}`);
  const notChecked = r.channels.filter((c) => c.check.startsWith("not checked"));
  if (notChecked.length) out.push(`not checked: ${notChecked.map((c) => `${c.topic} (${c.messageEncoding})`).join(", ")}`);
  out.push(r.ok ? "OK: no errors" : `FAILED: ${r.totalErrors} errors`);
  process.stdout.write(`${out.join("\n")}\n`);
}

main().catch((error) => {
  process.stderr.write(`mcap-check.mjs: ${error.stack ?? error}\n`);
  process.exit(2);
});
