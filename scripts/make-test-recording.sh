#!/usr/bin/env bash
# Regenerates tests/data/sim-paper.mcap, the recording CI replays with --check: the paper run
# with the paper's calibration errors and the adaptation thread, the rows the loop read.
# Run it (and commit the file) when the cycle's behaviour changes on purpose.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh release >&2
build/release/firmware/linetrack run -c config/sim-paper.yaml \
  --set sim.truth.time_offset_s=0.010 \
  --set sim.truth.optical_axis_rotation_rad=0.015 \
  --set sim.truth.scale_error=0.003 \
  --adapt --record tests/data/sim-paper.mcap >/dev/null
ls -l tests/data/sim-paper.mcap
