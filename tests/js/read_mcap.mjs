// Independent MCAP check with the reader Foxglove uses (@mcap/core).
// Usage: node read_mcap.mjs FILE.mcap
// Prints one JSON object on stdout: message counts per topic from an indexed read (chunk and summary
// CRCs validated) and from a linear stream read (chunk and data-section CRCs validated), the
// metadata records and the attachments. Exit code 1 (with {"ok": false, "error": ...}) on any problem.
import { open, readFile } from "node:fs/promises";
import zstd from "@foxglove/wasm-zstd";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";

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
    let firstLogTimeNs = null;
    let lastLogTimeNs = null;
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(message.channelId);
      count(perTopic, channel.topic);
      JSON.parse(new TextDecoder().decode(message.data));
      if (firstLogTimeNs === null) firstLogTimeNs = message.logTime;
      lastLogTimeNs = message.logTime;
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
    for (const channel of reader.channelsById.values()) {
      const schema = reader.schemasById.get(channel.schemaId);
      schemas[channel.topic] = { encoding: schema?.encoding, message_encoding: channel.messageEncoding };
    }
    return {
      messages_per_topic: perTopic,
      metadata,
      attachments,
      schemas,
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
