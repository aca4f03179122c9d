#!/usr/bin/env bash
# The main job: set-up, build, then the simulated paper cell (no hardware) on a virtual clock.
# Extra arguments go to `linetrack run`, e.g. scripts/run.sh --json --set sim.speed_mps=1.0
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh release >&2
exec build/release/firmware/linetrack run -c config/sim-paper.yaml "$@"
