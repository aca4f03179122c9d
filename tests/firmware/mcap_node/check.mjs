// Reads a linetrack recording with tools that are not ours: @mcap/core (the container, CRCs,
// indexes, summary), @foxglove/rosmsg + rosmsg2-serialization (every message decoded with the
// ros2msg schema embedded in the file). Prints one JSON object; exits non-zero on any error.
import { open } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const file = process.argv[2];
const handle = await open(file, "r");
const size = (await handle.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await handle.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
const decompressHandlers = await loadDecompressHandlers();

// 1. Streaming pass over every record, chunk CRCs checked.
const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(await readable.read(0n, BigInt(size)));
const records = {};
for (let r; (r = stream.nextRecord()); ) {
  records[r.type] = (records[r.type] ?? 0) + 1;
}
if (!stream.done()) {
  throw new Error("stream reader did not reach the footer");
}

// 2. Indexed pass: summary, statistics, messages through the chunk and message indexes.
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const decoders = new Map();
for (const [id, ch] of reader.channelsById) {
  const schema = reader.schemasById.get(ch.schemaId);
  const text = new TextDecoder().decode(schema.data);
  decoders.set(id, new MessageReader(parse(text, { ros2: true })));
}
const topics = {};
const first = {};
let messages = 0;
for await (const m of reader.readMessages({ validateCrcs: true })) {
  const ch = reader.channelsById.get(m.channelId);
  const decoded = decoders.get(m.channelId).readMessage(m.data);
  topics[ch.topic] = (topics[ch.topic] ?? 0) + 1;
  if (!(ch.topic in first)) {
    first[ch.topic] = decoded;
  }
  messages += 1;
}
const stats = reader.statistics;
const statCounts = {};
for (const [id, n] of stats.channelMessageCounts) {
  statCounts[reader.channelsById.get(id).topic] = Number(n);
}
const attachments = [];
for await (const a of reader.readAttachments({ validateCrcs: true })) {
  attachments.push(a.name);
}
const metadata = {};
for await (const m of reader.readMetadata()) {
  metadata[m.name] = Object.fromEntries(m.metadata);
}
const image = first["/camera/image"];
const joints = first["/robot/joints"];
console.log(JSON.stringify({
  library: reader.header.library,
  messages,
  statistics_messages: Number(stats.messageCount),
  chunks: reader.chunkIndexes.length,
  records,
  topics,
  statistics_topics: statCounts,
  attachments,
  metadata,
  schemas: Object.fromEntries([...reader.channelsById.values()].map(
    (c) => [c.topic, reader.schemasById.get(c.schemaId).name])),
  first_image: image && { width: image.width, height: image.height, encoding: image.encoding,
    step: image.step, bytes: image.data.length, stamp: image.header.stamp,
    frame_id: image.header.frame_id },
  first_joints: joints && { tick: Number(joints.tick), read: joints.read,
    position: Array.from(joints.position) },
}));
await handle.close();
