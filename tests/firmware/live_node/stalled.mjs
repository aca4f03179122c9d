// A stalled client during a realtime run: it subscribes to every channel and then never reads
// (its socket paused). The same run is made three times with the allocation probe preloaded
// (the loop thread's allocator calls): with the stalled client; with the live view but no
// client (the peer: the same loop work, the view's image rows included); without the live view.
// Checked: every run ends (completed, or a controlled stop), no allocator call on the loop
// thread in any, the stalled client's drops are counted; printed beside each other (not
// asserted: the machine is shared): the loop's timing of the three. Usage:
// node stalled.mjs PROBE.so LINETRACK CONFIG. Prints one JSON object; exits non-zero naming each
// failed check.
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";
import { startLinetrack } from "./linetrack.mjs";

const { FoxgloveClient } = wsProtocol;
const [probe, exe, config] = process.argv.slice(2);
const failures = [];
const check = (ok, what) => {
  if (!ok) failures.push(what);
};
const dir = mkdtempSync(join(tmpdir(), "linetrack-stalled-"));

async function run(name, extra, withClient) {
  const reportFile = join(dir, name + ".alloc");
  const linetrack = startLinetrack(exe, ["run", "--realtime", "-c", config, "--duration", "3",
    "--json", ...extra], { ...process.env, LD_PRELOAD: probe, LINETRACK_ALLOC_REPORT: reportFile });
  let ws = null;
  if (withClient) {
    const url = await linetrack.url;
    ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
    ws.on("message", (data, binary) => {
      if (binary) return;
      const m = JSON.parse(data.toString());
      if (m.op !== "advertise") return;
      ws.send(JSON.stringify({ op: "subscribe", subscriptions: m.channels.map((c) => ({ id: c.id, channelId: c.id })) }));
      ws._socket.pause(); // from here on it never reads: the kernel's buffers, then the server's, fill
    });
  }
  const code = await linetrack.exited;
  const stdout = linetrack.stdout();
  const stderr = linetrack.stderr();
  if (ws) ws.terminate();
  const line = readFileSync(reportFile, "utf8").trim().split("\n").filter((l) => l.startsWith("alloc-probe ")).at(-1) ?? "";
  const value = (k) => Number((new RegExp(`\\b${k}=(\\d+)`).exec(line) ?? [])[1] ?? NaN);
  const allocs = ["malloc", "calloc", "realloc", "memalign", "new"].reduce((a, k) => a + value(k), 0);
  // 1: the run ended by a controlled stop (a stall of this shared machine can lose the line);
  // what is judged here is the allocation count and the drops, as check_loop_allocations.sh.
  check(code === 0 || code === 1, `${name}: exit ${code}: ${stderr.slice(-1500)}`);
  check(line !== "", `${name}: no allocation report (the probe was not loaded)`);
  check(value("threads") === 1, `${name}: ${value("threads")} loop threads`);
  check(allocs === 0 && value("free") === 0, `${name}: ${allocs} allocator calls on the loop thread`);
  let summary = {};
  try {
    summary = JSON.parse(stdout);
  } catch {
    failures.push(`${name}: no summary`);
  }
  const client = /live view client 1 \([^)]*\): (\d+) sent, (\d+) dropped/.exec(stderr);
  return { code, stderr, summary, allocs, client: client ? { sent: Number(client[1]), dropped: Number(client[2]) } : null };
}

const stalled = await run("stalled", ["--live", "127.0.0.1:0", "--live-wait", "--set", "live.send_buffer_kb=64"], true);
const peer = await run("peer", ["--live", "127.0.0.1:0", "--set", "live.send_buffer_kb=64"], false);
const none = await run("none", [], false);
rmSync(dir, { recursive: true, force: true });
check(stalled.client !== null && stalled.client.dropped > 0,
  `the stalled client's drops were not counted: ${stalled.stderr.slice(-800)}`);
const timing = (s) => ({
  end: s.end?.reason,
  cycles: s.cycles,
  skipped_slots: s.timing?.skipped_slots,
  overruns: s.timing?.overruns,
  compute_p99_us: s.timing?.compute_us?.p99,
  compute_max_us: s.timing?.compute_us?.max,
  wakeup_p99_us: s.timing?.wakeup_latency_us?.p99,
  wakeup_max_us: s.timing?.wakeup_latency_us?.max,
});
console.log(JSON.stringify({
  stalled_client: stalled.client,
  loop_allocations: { stalled: stalled.allocs, peer: peer.allocs, none: none.allocs },
  timing: { stalled: timing(stalled.summary), peer_live_no_client: timing(peer.summary),
    no_live_view: timing(none.summary) },
  failures,
}, null, 1));
process.exit(failures.length === 0 ? 0 : 1);
