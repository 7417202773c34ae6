// Independent MCAP check for samllm's tests: decode a file with the TypeScript @mcap/core indexed reader
// (CRCs validated) and print, as JSON, its channels, schemas, statistics, metadata, per-topic message counts
// and the first N messages of each topic decoded from their JSON encoding.
// Usage: node read_mcap.js FILE [N]
"use strict";
const fs = require("node:fs/promises");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const fzstd = require("fzstd");

async function main() {
  const [file, nArg] = process.argv.slice(2);
  const keep = Number(nArg ?? 3);
  const handle = await fs.open(file, "r");
  const reader = await McapIndexedReader.Initialize({
    readable: new FileHandleReadable(handle),
    decompressHandlers: { zstd: (buf, size) => fzstd.decompress(buf, new Uint8Array(Number(size))) },
  });
  const channels = [...reader.channelsById.values()].map((c) => {
    const s = reader.schemasById.get(c.schemaId);
    return {
      id: c.id, topic: c.topic, messageEncoding: c.messageEncoding,
      schemaName: s?.name, schemaEncoding: s?.encoding, schema: s ? new TextDecoder().decode(s.data) : null,
    };
  });
  const metadata = [];
  for await (const m of reader.readMetadata()) metadata.push({ name: m.name, metadata: Object.fromEntries(m.metadata) });
  const counts = {};
  const messages = {};
  const decoder = new TextDecoder();
  let lastLog = -1n;
  let ordered = true;
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const topic = reader.channelsById.get(msg.channelId).topic;
    counts[topic] = (counts[topic] ?? 0) + 1;
    if (msg.logTime < lastLog) ordered = false;
    lastLog = msg.logTime;
    const decoded = JSON.parse(decoder.decode(msg.data)); // every samllm channel is JSON-encoded
    if ((messages[topic] ??= []).length < keep) {
      messages[topic].push({ logTime: msg.logTime.toString(), publishTime: msg.publishTime.toString(), data: decoded });
    }
  }
  // File order (not the index's log-time order): records as they lie in the file, chunks decompressed.
  const stream = new McapStreamReader({
    decompressHandlers: { zstd: (buf, size) => fzstd.decompress(buf, new Uint8Array(Number(size))) },
  });
  stream.append(new Uint8Array(await fs.readFile(file)));
  let fileOrdered = true;
  let lastFile = -1n;
  for (let rec; (rec = stream.nextRecord()) !== undefined;) {
    if (rec.type === "Message") {
      if (rec.logTime < lastFile) fileOrdered = false;
      lastFile = rec.logTime;
    }
  }
  const stats = reader.statistics;
  console.log(JSON.stringify({
    library: reader.header.library, profile: reader.header.profile, channels, metadata, counts, messages, ordered, fileOrdered,
    statistics: stats ? {
      messageCount: stats.messageCount.toString(),
      channelMessageCounts: Object.fromEntries([...stats.channelMessageCounts].map(([k, v]) => [k, v.toString()])),
    } : null,
    chunkCount: reader.chunkIndexes.length,
    chunkCompression: [...new Set(reader.chunkIndexes.map((c) => c.compression))],
  }));
  await handle.close();
}

main().catch((err) => { console.error(String(err?.stack ?? err)); process.exit(1); });
