#!/usr/bin/env bash
# The main job: set-up, build, then the paper's Table 1 reproduced on the simulated cell (no
# hardware): the paper's calibration errors (10 ms, 0.015 rad, 0.3 %) as the simulated truth,
# the test motion, the adaptation, and the six rows side by side with the paper's figures.
# Extra arguments go to `linetrack experiment table1`, e.g. --json or --set sim.seed=3.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh release >&2
out="${LINETRACK_OUT:-out/table1}"
build/release/firmware/linetrack experiment table1 -c config/sim-paper.yaml --out "$out" \
  --set sim.truth.time_offset_s=0.010 \
  --set sim.truth.optical_axis_rotation_rad=0.015 \
  --set sim.truth.scale_error=0.003 "$@"
