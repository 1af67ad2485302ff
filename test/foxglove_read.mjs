// Opens an MCAP recording the way Foxglove does: @mcap/core's indexed reader (summary,
// chunk indexes, zstd via @mcap/support), each channel's ros2msg schema parsed by
// @foxglove/rosmsg with {ros2: true} (dependency names are matched exactly), every message
// decoded with @foxglove/rosmsg2-serialization.  Prints one JSON document on stdout:
// {channels: {topic: {schema, encoding, metadata, count, stamps: [[sec, nanosec], ...]}},
//  metadata: {name: {...}}, first: {topic: decoded message}}.  Exit code 1 on any error.
// Usage: node foxglove_read.mjs FILE.mcap   (NODE_PATH = the directory holding node_modules)
import { open } from "node:fs/promises";
import { createRequire } from "node:module";
import path from "node:path";

const require = createRequire(path.join(process.env.RGPC_NODE_MODULES, "x.js"));
const { McapIndexedReader } = require("@mcap/core");
const { loadDecompressHandlers } = require("@mcap/support");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

const fh = await open(process.argv[2], "r");
const readable = {
  size: async () => BigInt((await fh.stat()).size),
  read: async (offset, size) => {
    const buf = new Uint8Array(Number(size));
    await fh.read(buf, 0, Number(size), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable, decompressHandlers: await loadDecompressHandlers() });
const out = { profile: reader.header.profile, channels: {}, metadata: {}, first: {} };
const readers = new Map();
for (const [id, ch] of reader.channelsById) {
  const schema = reader.schemasById.get(ch.schemaId);
  const text = new TextDecoder().decode(schema.data);
  readers.set(id, new MessageReader(parse(text, { ros2: true })));   // throws on a bad name
  out.channels[ch.topic] = { schema: schema.name, schema_encoding: schema.encoding,
    encoding: ch.messageEncoding, metadata: Object.fromEntries(ch.metadata), count: 0,
    stamps: [] };
}
const replacer = (_k, v) => (typeof v === "bigint" ? Number(v) : ArrayBuffer.isView(v) ? Array.from(v) : v);
for await (const msg of reader.readMessages({ validateCrcs: true })) {
  const ch = reader.channelsById.get(msg.channelId);
  const decoded = readers.get(msg.channelId).readMessage(msg.data);
  const rec = out.channels[ch.topic];
  rec.count += 1;
  const stamp = decoded.header?.stamp ?? decoded.clock;
  if (stamp) rec.stamps.push([stamp.sec, stamp.nanosec]);
  if (!(ch.topic in out.first)) out.first[ch.topic] = JSON.parse(JSON.stringify(decoded, replacer));
}
for await (const m of reader.readMetadata()) out.metadata[m.name] = Object.fromEntries(m.metadata);
await fh.close();
process.stdout.write(JSON.stringify(out));
