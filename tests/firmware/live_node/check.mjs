// Watches a running linetrack with Foxglove's own client: @foxglove/ws-protocol's FoxgloveClient
// over the ws package, every message decoded with the ros2msg schema the server advertised
// (@foxglove/rosmsg + rosmsg2-serialization), and compares what it saw with the run's own
// summary. Usage: node check.mjs LINETRACK run ... --live 127.0.0.1:0 --live-wait --json
// (the arguments are linetrack's; the URL is read from its standard error). Prints one JSON
// object; exits non-zero, naming each failed check, when one fails.
import { readFileSync } from "node:fs";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { startLinetrack } from "./linetrack.mjs";

const [exe, ...args] = process.argv.slice(2);
const run = startLinetrack(exe, args);
const url = await run.url;

const client = new FoxgloveClient({
  ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
});
const channels = new Map(); // channel id -> { topic, reader }
const bySub = new Map(); // subscription id -> channel id
const topics = {}; // topic -> decoded messages
const statuses = [];
let serverInfo = null;
client.on("serverInfo", (info) => (serverInfo = info));
client.on("status", (s) => statuses.push(s));
client.on("advertise", (list) => {
  for (const ch of list) {
    if (ch.encoding !== "cdr" || ch.schemaEncoding !== "ros2msg") {
      throw new Error(`channel ${ch.topic}: encoding ${ch.encoding}/${ch.schemaEncoding}`);
    }
    const definitions = parse(ch.schema, { ros2: true });
    channels.set(ch.id, {
      topic: ch.topic,
      reader: new MessageReader(definitions),
      fields: definitions[0].definitions.map((d) => d.name),
    });
    bySub.set(client.subscribe(ch.id), ch.id);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const ch = channels.get(bySub.get(subscriptionId));
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  (topics[ch.topic] ??= []).push(ch.reader.readMessage(bytes));
});
const closed = new Promise((resolve) => client.on("close", resolve));
const code = await run.exited;
const stderr = run.stderr();
await Promise.race([closed, new Promise((r) => setTimeout(r, 5000))]);
client.close();

const failures = [];
const check = (ok, what) => {
  if (!ok) failures.push(what);
};
check(code === 0, `linetrack exited with ${code}: ${stderr.slice(-2000)}`);
const summary = JSON.parse(run.stdout());
const count = (t) => (topics[t] ?? []).length;
const expected = ["/robot/joints", "/camera/frame", "/camera/image", "/loop/params", "/loop/events",
  "/robot/setpoint", "/loop/cycle", "/loop/timing", "/recorder/stats", "/robot/clock",
  "/camera/pulse", "/loop/feedforward", "/live/image", "/adapt/estimate", "/sim/path_error"];
const advertised = [...channels.values()].map((c) => c.topic);
for (const t of expected) check(advertised.includes(t), `channel ${t} not advertised`);
check(serverInfo !== null && serverInfo.name.startsWith("linetrack"), "no serverInfo");
check(statuses.every((s) => s.level < 2), `error status: ${JSON.stringify(statuses)}`);

// What the server and the recorder say they dropped (their lines on standard error).
const m1 = /\((\d+) cycles and (\d+) frames dropped by full rings\)/.exec(stderr);
const ringDropped = m1 ? Number(m1[1]) : NaN;
const m2 = /live view: \d+ messages published \((\d+) dropped/.exec(stderr);
const queueDropped = m2 ? Number(m2[1]) : NaN;
const m3 = /live view client 1 \([^)]*\): (\d+) sent, (\d+) dropped/.exec(stderr);
const clientDropped = m3 ? Number(m3[2]) : NaN;
const lossless = ringDropped === 0 && queueDropped === 0 && clientDropped === 0;

// Cycles: one /loop/cycle (and /loop/timing, /robot/joints) per cycle, ticks in order.
const ticks = (topics["/loop/cycle"] ?? []).map((c) => Number(c.tick));
check(ticks.every((t, i) => i === 0 || t > ticks[i - 1]), "cycle ticks out of order");
check(count("/loop/cycle") + (lossless ? 0 : ringDropped + queueDropped + clientDropped) >=
  summary.cycles, `cycles: ${count("/loop/cycle")} received of ${summary.cycles}`);
check(count("/loop/cycle") <= summary.cycles, `more cycles than the run had`);
if (lossless) {
  check(count("/loop/cycle") === summary.cycles, `cycles: ${count("/loop/cycle")} != ${summary.cycles}`);
  check(count("/loop/timing") === summary.cycles, "timing messages != cycles");
  check(count("/robot/joints") === summary.cycles, "joint samples != cycles");
}

// The path error the client saw against the summary's: every evaluated value within the
// summary's max; without drops the same mean and max (the values are the summary's own).
const errors = (topics["/sim/path_error"] ?? []).filter((p) => p.evaluated);
const abs = errors.map((p) => Math.abs(p.path_error_mm));
const liveMax = Math.max(...abs);
const liveMean = abs.reduce((a, b) => a + b, 0) / abs.length;
check(abs.length > 0, "no evaluated path error");
check(liveMax <= summary.max_path_error_mm, `path error ${liveMax} above the summary's max`);
if (lossless) {
  check(abs.length === summary.cycles_evaluated, `evaluated ${abs.length} != ${summary.cycles_evaluated}`);
  check(liveMax === summary.max_path_error_mm, `max ${liveMax} != ${summary.max_path_error_mm}`);
  check(Math.abs(liveMean - summary.mean_path_error_mm) <= 1e-9 * summary.mean_path_error_mm,
    `mean ${liveMean} != ${summary.mean_path_error_mm}`);
}

// The view's image: rgb8, consistent sizes, the rows read marked red at the left edge.
const images = topics["/live/image"] ?? [];
check(images.length > 0, "no /live/image");
let markedRows = 0;
for (const im of images) {
  check(im.encoding === "rgb8" && im.step === im.width * 3 && im.data.length === im.height * im.step,
    `image ${im.width}x${im.height} ${im.encoding} step ${im.step} data ${im.data.length}`);
  for (let y = 0; y < im.height; ++y) {
    const at = y * im.step;
    markedRows += im.data[at] === 255 && im.data[at + 1] === 0 && im.data[at + 2] === 0 ? 1 : 0;
  }
}
check(markedRows > 0, "no row marked as read in any image");
const frames = (topics["/camera/frame"] ?? []).filter((f) => f.pixels).length;

// The adaptation's estimates (with --adapt), with their standard errors.
const estimates = topics["/adapt/estimate"] ?? [];
if (args.includes("--adapt")) {
  check(estimates.length > 0, "no /adapt/estimate with --adapt");
  check(estimates.every((e) => Number.isFinite(e.rotation_se_rad)), "an estimate without its standard error");
}

// The shipped layout (docs/foxglove-layout.json) names only topics and fields the server
// advertises, so that it cannot drift from the schemas.
const layout = JSON.parse(readFileSync(new URL("../../../docs/foxglove-layout.json", import.meta.url)));
const schemaFields = new Map();
for (const c of channels.values()) {
  schemaFields.set(c.topic, c.fields);
}
const layoutPaths = [];
for (const [id, cfg] of Object.entries(layout.configById)) {
  for (const p of cfg.paths ?? []) layoutPaths.push([id, p.value]);
  if (cfg.topicPath) layoutPaths.push([id, cfg.topicPath]);
  if (cfg.imageMode?.imageTopic) layoutPaths.push([id, cfg.imageMode.imageTopic]);
}
for (const [id, path] of layoutPaths) {
  const dot = path.indexOf(".");
  const topic = dot < 0 ? path : path.slice(0, dot);
  const field = dot < 0 ? null : path.slice(dot + 1);
  check(schemaFields.has(topic), `layout ${id}: topic ${topic} not advertised`);
  check(field === null || (schemaFields.get(topic) ?? []).includes(field), `layout ${id}: ${path}: no such field`);
}

const last = estimates.at(-1);
console.log(JSON.stringify({
  url,
  channels: advertised.length,
  messages: Object.fromEntries(Object.entries(topics).map(([t, v]) => [t, v.length])),
  summary_cycles: summary.cycles,
  ring_dropped: ringDropped,
  queue_dropped: queueDropped,
  client_dropped: clientDropped,
  evaluated: abs.length,
  path_error_mm: { live_mean: liveMean, live_max: liveMax, summary_mean: summary.mean_path_error_mm, summary_max: summary.max_path_error_mm },
  images: images.length,
  frames_with_pixels: frames,
  last_estimate: last ? { rotation_rad: last.rotation_rad, se_rad: last.rotation_se_rad, accepted: last.accepted } : null,
  statuses: statuses.length,
  layout_paths: layoutPaths.length,
  failures,
}, null, 1));
process.exit(failures.length === 0 ? 0 : 1);
