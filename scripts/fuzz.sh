#!/usr/bin/env bash
# libFuzzer on the MCAP reader and the recording decoder (tests/fuzz/), ASan + UBSan.
# Usage: scripts/fuzz.sh [SECONDS]   (default 60; CI runs a short bounded session, run it long
# by hand). The corpus is kept in build/fuzz/corpus between runs; crashes go to
# build/fuzz/artifacts and fail the script.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
scripts/setup.sh
scripts/build.sh release >/dev/null
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz --target mcap_reader_fuzzer >/dev/null
corpus=build/fuzz/corpus
artifacts=build/fuzz/artifacts
mkdir -p "$corpus" "$artifacts"
if [[ -z "$(ls -A "$corpus")" ]]; then
  # Seeds: a short recording (5 cycles), its first half, and an uncompressed-looking prefix.
  build/release/firmware/linetrack run -c config/sim-paper.yaml --duration 0.1 \
    --record "$corpus/seed.mcap" >/dev/null 2>&1
  head -c "$(($(stat -c %s "$corpus/seed.mcap") / 2))" "$corpus/seed.mcap" >"$corpus/seed-half.mcap"
fi
log=build/fuzz/last.log
set +e
build/fuzz/tests/fuzz/mcap_reader_fuzzer "$corpus" -max_total_time="$seconds" -max_len=131072 \
  -timeout=10 -rss_limit_mb=2048 -artifact_prefix="$artifacts/" -print_final_stats=1 2>"$log"
rc=$?
set -e
execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
crashes=$(find "$artifacts" -type f | wc -l)
echo "fuzz: ${execs} executions in ${seconds} s, corpus $(ls "$corpus" | wc -l) inputs," \
  "findings ${crashes} (${artifacts})"
if ((rc != 0 || crashes > 0)); then
  tail -40 "$log"
  exit 1
fi
