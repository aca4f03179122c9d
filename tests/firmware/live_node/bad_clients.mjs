// Bad clients against a running linetrack's live view, while a good one (Foxglove's own
// client) watches: malformed JSON, unknown ops, subscriptions to channels that do not exist or
// with an id in use, a flood of subscribe requests, a binary message, an oversized request, one
// client too many, a client without the subprotocol, and (second run, with live.token) a client
// without the token; and a client connecting late, which gets the current state at once. Each must be refused or ignored with a status message (or, where the
// protocol has none, a refused handshake or a close code), and the good client must go on
// receiving. Each run ends by SIGTERM (a controlled stop) once its checks are done, so that no
// check races the run's end. Usage: node bad_clients.mjs LINETRACK CONFIG. Prints one JSON object; exits
// non-zero naming each failed check.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";
import { startLinetrack } from "./linetrack.mjs";

const { FoxgloveClient } = wsProtocol;
const [exe, config] = process.argv.slice(2);
const failures = [];
const check = (ok, what) => {
  if (!ok) failures.push(what);
};
const report = {};

function start(extra) {
  // Slowly along the path (0.03 m/s: the shipped line takes some 50 s), so that the run outlasts
  // the checks on a loaded machine; SIGTERM ends it once they are done.
  return startLinetrack(exe, ["run", "--realtime", "-c", config, "--live", "127.0.0.1:0",
    "--live-wait", "--json", "--set", "cell.reference.speed_mps=0.03", ...extra]);
}

// A raw client: its statuses, and how it ended.
function raw(url, protocols = [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) {
  const ws = new WebSocket(url, protocols, { handshakeTimeout: 20000 });
  const c = { ws, statuses: [], advertised: [], closeCode: null, refused: null };
  c.opened = new Promise((resolve) => {
    ws.on("open", () => resolve(true));
    ws.on("unexpected-response", (_req, res) => {
      c.refused = res.statusCode;
      resolve(false);
    });
    ws.on("error", () => resolve(false));
  });
  ws.on("message", (data, binary) => {
    if (binary) return;
    const m = JSON.parse(data.toString());
    if (m.op === "status") c.statuses.push(m);
    if (m.op === "advertise") c.advertised.push(...m.channels);
  });
  c.closed = new Promise((resolve) => ws.on("close", (code) => resolve((c.closeCode = code))));
  return c;
}
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
// Waits (with patience, never a fixed time) until @p pred holds.
// After a first failure the rest is not waited for (the first says what broke).
async function until(pred, what, patienceMs = 20000) {
  if (failures.length > 0) return pred();
  const end = Date.now() + patienceMs;
  while (!pred()) {
    if (Date.now() > end) {
      failures.push("timed out waiting for " + what);
      return false;
    }
    await sleep(10);
  }
  return true;
}
// A client's close, with patience (a dead server would never close it).
async function closed(c, what) {
  const r = await Promise.race([c.closed, sleep(failures.length > 0 ? 0 : 20000).then(() => "timeout")]);
  if (r === "timeout") failures.push(`timed out waiting for ${what} to be closed`);
}
const statusWith = (c, level, text) =>
  c.statuses.some((s) => s.level === level && s.message.includes(text));

// --- Run 1: two clients at most.
{
  const run = start(["--set", "live.max_clients=2"]);
  const url = await run.url;
  // The good client: Foxglove's own, subscribed to the cycles.
  const good = new FoxgloveClient({ ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
  let received = 0;
  const goodEvents = []; // the ticks of the /loop/events the good client got
  let eventsSub = -1;
  good.on("advertise", (list) => {
    good.subscribe(list.find((c) => c.topic === "/loop/cycle").id);
    eventsSub = good.subscribe(list.find((c) => c.topic === "/loop/events").id);
  });
  good.on("message", (m) => {
    if (m.subscriptionId === eventsSub) {
      goodEvents.push(Number(m.data.getBigInt64(4, true))); // CDR: header, then the tick
    } else {
      ++received;
    }
  });
  await until(() => received > 0, "the good client's first message");

  const bad = raw(url);
  check(await bad.opened, "the bad client could not connect");
  if (!(await until(() => bad.advertised.length > 0, "advertise to the bad client"))) {
    console.log(JSON.stringify({ failures, bad: { statuses: bad.statuses, close: bad.closeCode } }));
    process.exit(1);
  }
  const cycle = bad.advertised.find((c) => c.topic === "/loop/cycle").id;
  const send = (x) => bad.ws.send(typeof x === "string" ? x : JSON.stringify(x));
  send("{ this is not json");
  await until(() => statusWith(bad, 2, "malformed request"), "a status for malformed JSON");
  send({ op: 42 });
  await until(() => statusWith(bad, 2, "no string field 'op'"), "a status for a non-string op");
  send({ op: "getParameters", parameterNames: [] });
  await until(() => statusWith(bad, 1, "op 'getParameters' is not served"), "a status for an unknown op");
  // An op whose echo in the status is cut inside a UTF-8 character (it ended the server once).
  send({ op: "a" + "\u00e9".repeat(40) });
  await until(() => statusWith(bad, 1, "op 'a\u00e9\u00e9"), "a status for a non-ASCII op");
  send({ op: "subscribe", subscriptions: [{ id: 7, channelId: 9999 }] });
  await until(() => statusWith(bad, 1, "no channel 9999"), "a status for an unknown channel");
  send({ op: "subscribe", subscriptions: [{ id: 7, channelId: cycle }] });
  send({ op: "subscribe", subscriptions: [{ id: 7, channelId: cycle + 1 }] });
  await until(() => statusWith(bad, 2, "subscription id 7 is in use"), "a status for an id in use");
  send({ op: "subscribe", subscriptions: [{ id: "x", channelId: cycle }] });
  await until(() => statusWith(bad, 2, "unsigned 32-bit 'id'"), "a status for a bad id");
  send({ op: "unsubscribe", subscriptionIds: [12345] });
  await until(() => statusWith(bad, 1, "no subscription 12345"), "a status for an unknown unsubscribe");
  bad.ws.send(Buffer.from([1, 2, 3]), { binary: true });
  await until(() => statusWith(bad, 2, "binary messages from clients"), "a status for a binary message");
  // A flood: 5000 subscribe requests for the channel subscribed already.
  const before = bad.statuses.length;
  for (let i = 0; i < 5000; ++i) {
    send({ op: "subscribe", subscriptions: [{ id: 100 + i, channelId: cycle }] });
  }
  await until(() => bad.statuses.length - before >= 5000 || bad.closeCode !== null, "the flood's statuses");
  report.flood_statuses = bad.statuses.length - before;
  const afterFlood = received;
  await until(() => received > afterFlood + 10, "the good client's messages after the flood");

  // One client too many (the good and the bad one are two).
  const third = raw(url);
  await closed(third, "the client too many");
  check(third.closeCode === 1013, `the third client closed with ${third.closeCode}, not 1013`);
  check(statusWith(third, 2, "too many clients"), "no status for the client too many");
  check(third.advertised.length === 0, "the client too many got the channels");
  // A client without the subprotocol: the handshake is refused.
  const plain = raw(url, []);
  check((await plain.opened) === false && plain.refused === 400,
    `a client without the subprotocol: ${plain.refused}`);
  // An oversized request closes only its own connection (1009, message too big).
  bad.ws.send(JSON.stringify({ op: "subscribe", pad: "x".repeat(200000) }));
  await closed(bad, "the oversized request's client");
  check(bad.closeCode === 1009, `the oversized request closed with ${bad.closeCode}, not 1009`);
  const afterBad = received;
  await until(() => received > afterBad + 10, "the good client's messages after the bad one left");
  // A client that connects late gets the current state at once: /loop/events had its start
  // event at the run's first cycle, long before this subscription.
  const late = new FoxgloveClient({ ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
  const lateEvents = [];
  late.on("advertise", (list) => late.subscribe(list.find((c) => c.topic === "/loop/events").id));
  late.on("message", (m) => lateEvents.push(Number(m.data.getBigInt64(4, true))));
  const eventsBefore = [...goodEvents];
  await until(() => lateEvents.length > 0, "the current state for a late client");
  // Sent at the subscription: the newest event the good client had before the late one came
  // (a new event in between would be newer still: then the good client has it too).
  await until(() => goodEvents.includes(lateEvents[0]), "the late client's event at the good one");
  check(goodEvents.includes(lateEvents[0]) && lateEvents[0] >= (eventsBefore.at(-1) ?? -1),
    `the late client's first event (tick ${lateEvents[0]}) is not the newest state ` +
    `(the good client's: ${goodEvents.slice(-3)})`);
  late.close();
  run.child.kill("SIGTERM"); // a controlled stop: the checks are done
  const code = await run.exited;
  check(code === 0, `run 1 exited with ${code}: ${run.stderr().slice(-1500)}`);
  const m = /live view: \d+ messages published \(\d+ dropped: the server thread behind\), (\d+) clients served, (\d+) refused/.exec(run.stderr());
  check(m && m[1] === "3" && m[2] === "2", `run 1's counts: ${m ? m[0] : run.stderr().slice(-500)}`);
  report.run1 = { good_received: received, bad_statuses: bad.statuses.length, served_refused: m ? [m[1], m[2]] : null };
}

// --- Run 2: with a token.
{
  const run = start(["--set", "live.token=s3cret-token"]);
  const url = await run.url;
  const without = raw(url);
  await closed(without, "the client without the token");
  check(without.closeCode === 1008, `without the token: closed with ${without.closeCode}, not 1008`);
  check(statusWith(without, 2, "requires a token"), "no status for the missing token");
  check(without.advertised.length === 0, "a client without the token got the channels");
  const wrong = raw(url + "?token=s3cret-tokeN");
  await closed(wrong, "the client with a wrong token");
  check(wrong.closeCode === 1008, `a wrong token: closed with ${wrong.closeCode}`);
  const good = new FoxgloveClient({ ws: new WebSocket(url + "?token=s3cret-token", [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
  let received = 0;
  good.on("advertise", (list) => good.subscribe(list.find((c) => c.topic === "/loop/cycle").id));
  good.on("message", () => ++received);
  await until(() => received > 10, "messages for the client with the token");
  good.close();
  run.child.kill("SIGTERM");
  const code = await run.exited;
  check(code === 0, `run 2 exited with ${code}: ${run.stderr().slice(-1500)}`);
  report.run2 = { with_token_received: received };
}

console.log(JSON.stringify({ ...report, failures }, null, 1));
process.exit(failures.length === 0 ? 0 : 1);
