// A Foxglove viewer's side of the live view, with Foxglove's own client: @foxglove/ws-protocol's
// FoxgloveClient (subprotocol foxglove.websocket.v1, the one Lichtblick offers) over the `ws`
// package, each channel's ros2msg schema parsed by @foxglove/rosmsg and the CDR messages decoded
// by @foxglove/rosmsg2-serialization, as the viewer does.
// Usage: node foxglove_live_client.mjs URL SECONDS TOPIC_SUFFIX... (RGPC_NODE_MODULES set)
// Subscribes to the channels whose topic ends with a suffix, collects SECONDS s, then gets
// /controller.law and sets it to a bogus value.  Prints one JSON document:
// {protocol, serverInfo, channels: [...], stamps: {topic: [ns...]}, times: n,
//  law: value, refused: [status...], lawAfter: value}.  Exit code 1 on any error.
import { createRequire } from "node:module";
import path from "node:path";

const require = createRequire(path.join(process.env.RGPC_NODE_MODULES, "x.js"));
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const WebSocket = require("ws");

const [url, seconds, ...suffixes] = process.argv.slice(2);
const out = { channels: [], stamps: {}, times: 0, refused: [] };
const fail = (e) => { console.error(String(e && e.stack || e)); process.exit(1); };
setTimeout(() => fail("timed out"), (Number(seconds) + 20) * 1000);
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const subs = new Map();       // subscription id → {topic, reader}
let collecting = true;
const pending = new Map();    // request id → resolve
client.on("error", fail);
client.on("open", () => { out.protocol = ws.protocol; });
client.on("serverInfo", (info) => { out.serverInfo = info; });
client.on("advertise", (channels) => {
  for (const ch of channels) {
    out.channels.push(ch);
    if (!suffixes.some((s) => ch.topic.endsWith(s))) continue;
    const reader = new MessageReader(parse(ch.schema, { ros2: true }));
    subs.set(client.subscribe(ch.id), { topic: ch.topic, reader });
    out.stamps[ch.topic] = [];
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const sub = subs.get(subscriptionId);
  if (!collecting || !sub) return;
  const msg = sub.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  out.stamps[sub.topic].push(msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec);
});
client.on("time", () => { out.times += 1; });
client.on("status", (s) => { out.refused.push(s); });
client.on("parameterValues", (p) => { const r = pending.get(p.id); if (r) r(p.parameters); });
const request = (fn, id) => new Promise((resolve) => { pending.set(id, resolve); fn(id); });
await new Promise((r) => setTimeout(r, Number(seconds) * 1000));
collecting = false;
const got = await request((id) => client.getParameters(["/controller.law"], id), "get");
out.law = got.find((p) => p.name === "/controller.law")?.value;
const after = await request((id) => client.setParameters(
  [{ name: "/controller.law", value: "no_such_law" }], id), "set");
out.lawAfter = after.find((p) => p.name === "/controller.law")?.value;
client.close();
process.stdout.write(JSON.stringify(out));
process.exit(0);
