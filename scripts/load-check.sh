#!/usr/bin/env bash
# The GigE Vision loop under CPU load: `run --realtime` on sim-paper with the cell served as
# Aravis' fake camera on loopback (inside a private network namespace), while stress-ng keeps
# every CPU busy. Prints per run how many frames were used, dropped by the driver's checks and
# used for another slot than their own (by the served frames' truth tag: must be 0 whatever the
# load). Not part of scripts/test.sh (it loads the machine on purpose); a measurement for
# docs/cameras.md. Usage: scripts/load-check.sh [runs] [build dir]
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
build=${2:-build/release}
bin=$build/firmware/linetrack
[ -x "$bin" ] || { echo "load-check: $bin missing (build first)" >&2; exit 2; }
command -v stress-ng >/dev/null || { echo "load-check: stress-ng missing (scripts/setup.sh)" >&2; exit 2; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
bad=0
for i in $(seq 1 "$runs"); do
  stress-ng --cpu "$(nproc)" --timeout 20s --quiet &
  load=$!
  sleep 1
  rc=0
  unshare -n sh -c "ip link set lo up && exec $bin run --realtime --json -c config/sim-paper.yaml \
    --set camera.driver=aravis --set sim.gige.serve=true" >"$out/run.json" 2>"$out/run.err" || rc=$?
  kill "$load" 2>/dev/null || true
  wait "$load" 2>/dev/null || true
  python3 - "$out/run.json" "$i" "$rc" <<'PY' || bad=1
import json, sys
d = json.load(open(sys.argv[1]))
c = d["camera"]
print(f"run {sys.argv[2]}: exit {sys.argv[3]}, end {d['end']['reason']}, frames used {c['frames']} "
      f"of {c['triggers']} triggers, dropped: stamp_rejected {c['stamp_rejected']} "
      f"incomplete {c['incomplete']} timeouts {c['timeouts']} resyncs {c['trigger_resyncs']} "
      f"skipped triggers {c['triggers_skipped']}; misassociated {c['frames_misassociated']}; "
      f"mean path error {d['mean_path_error_mm']:.3f} mm")
sys.exit(1 if c["frames_misassociated"] != 0 else 0)
PY
done
[ "$bad" = 0 ] && echo "load-check: 0 frames used for another slot in $runs runs" || {
  echo "load-check: frames used for another slot" >&2; exit 1; }
