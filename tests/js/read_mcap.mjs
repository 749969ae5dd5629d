// Independent MCAP check with the reader Foxglove uses (@mcap/core).
// Usage: node read_mcap.mjs FILE.mcap
// Prints one JSON object on stdout: message counts per topic from an indexed read (chunk and summary
// CRCs validated) and from a linear stream read (chunk and data-section CRCs validated), the
// metadata records and the attachments. Every message is decoded as Foxglove decodes it: JSON with
// JSON.parse, ros2msg/cdr with @foxglove/rosmsg + @foxglove/rosmsg2-serialization (Foxglove's own
// parsers); the first message of each topic is printed, and the checks Foxglove users care about:
// log times are absolute (after 2020-01-01) and no two schemas are duplicates.
// Exit code 1 (with {"ok": false, "error": ...}) on any problem.
import { open, readFile } from "node:fs/promises";
import zstd from "@foxglove/wasm-zstd";
import { parse as parseMessageDefinition } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";

const EPOCH_2020_NS = 1577836800n * 1000000000n;

function plain(value) {
  // bigint and typed arrays → JSON-friendly values
  if (typeof value === "bigint") return value.toString();
  if (ArrayBuffer.isView(value)) return Array.from(value, plain);
  if (Array.isArray(value)) return value.map(plain);
  if (value && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

function decoderFor(schema, channel) {
  if (channel.messageEncoding === "json") return (data) => JSON.parse(new TextDecoder().decode(data));
  if (channel.messageEncoding === "cdr" && schema?.encoding === "ros2msg") {
    const reader = new MessageReader(parseMessageDefinition(new TextDecoder().decode(schema.data), { ros2: true }));
    return (data) => reader.readMessage(data);
  }
  throw new Error(`no decoder for ${channel.topic}: ${channel.messageEncoding} / ${schema?.encoding}`);
}

const decompressHandlers = {
  zstd: (buffer, decompressedSize) => zstd.decompress(buffer, Number(decompressedSize)),
};

function count(map, key) {
  map[key] = (map[key] ?? 0) + 1;
}

async function indexedRead(path) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers,
    });
    const perTopic = {};
    const firstMessage = {};
    const decoders = new Map();
    let firstLogTimeNs = null;
    let lastLogTimeNs = null;
    let minLogTimeNs = null;
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(message.channelId);
      count(perTopic, channel.topic);
      if (!decoders.has(channel.id)) {
        decoders.set(channel.id, decoderFor(reader.schemasById.get(channel.schemaId), channel));
      }
      const decoded = decoders.get(channel.id)(message.data);
      if (!(channel.topic in firstMessage)) firstMessage[channel.topic] = plain(decoded);
      if (firstLogTimeNs === null) firstLogTimeNs = message.logTime;
      if (minLogTimeNs === null || message.logTime < minLogTimeNs) minLogTimeNs = message.logTime;
      lastLogTimeNs = message.logTime;
    }
    const schemaKeys = new Set();
    const schemaNames = new Set();
    let duplicateSchemas = 0;
    for (const schema of reader.schemasById.values()) {
      const key = `${schema.encoding}\u0000${new TextDecoder().decode(schema.data)}`;
      if (schemaKeys.has(key) || schemaNames.has(schema.name)) duplicateSchemas += 1;
      schemaKeys.add(key);
      schemaNames.add(schema.name);
    }
    const metadata = [];
    for await (const record of reader.readMetadata()) {
      metadata.push({ name: record.name, metadata: Object.fromEntries(record.metadata) });
    }
    const attachments = [];
    for await (const record of reader.readAttachments({ validateCrcs: true })) {
      attachments.push({ name: record.name, media_type: record.mediaType, size: record.data.byteLength });
    }
    const schemas = {};
    const channelMetadata = {};
    for (const channel of reader.channelsById.values()) {
      const schema = reader.schemasById.get(channel.schemaId);
      schemas[channel.topic] = { encoding: schema?.encoding, message_encoding: channel.messageEncoding };
      channelMetadata[channel.topic] = Object.fromEntries(channel.metadata);
    }
    return {
      messages_per_topic: perTopic,
      metadata,
      attachments,
      schemas,
      schema_count: reader.schemasById.size,
      duplicate_schemas: duplicateSchemas,
      channel_metadata: channelMetadata,
      first_message: firstMessage,
      log_times_absolute: minLogTimeNs === null ? null : minLogTimeNs >= EPOCH_2020_NS,
      first_log_time_ns: firstLogTimeNs === null ? null : firstLogTimeNs.toString(),
      last_log_time_ns: lastLogTimeNs === null ? null : lastLogTimeNs.toString(),
      chunk_count: reader.chunkIndexes.length,
      data_section_crc: reader.dataSectionCrc ?? null,
    };
  } finally {
    await handle.close();
  }
}

async function streamRead(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(path));
  const perTopic = {};
  const topics = new Map();
  let sawFooter = false;
  let dataEndCrc = null;
  for (let record; (record = reader.nextRecord()); ) {
    if (record.type === "Channel") topics.set(record.id, record.topic);
    else if (record.type === "Message") count(perTopic, topics.get(record.channelId));
    else if (record.type === "DataEnd") dataEndCrc = record.dataSectionCrc;
    else if (record.type === "Footer") sawFooter = true;
  }
  if (!reader.done() || !sawFooter) {
    throw new Error(`stream ended without a footer (${reader.bytesRemaining()} bytes left over): truncated`);
  }
  return { messages_per_topic: perTopic, data_section_crc: dataEndCrc };
}

const path = process.argv[2];
try {
  if (!path) throw new Error("usage: node read_mcap.mjs FILE.mcap");
  await zstd.isLoaded;
  const indexed = await indexedRead(path);
  const stream = await streamRead(path);
  process.stdout.write(JSON.stringify({ ok: true, file: path, indexed, stream }) + "\n");
} catch (error) {
  process.stdout.write(JSON.stringify({ ok: false, file: path, error: String(error?.message ?? error) }) + "\n");
  process.exit(1);
}
