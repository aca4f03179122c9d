#!/usr/bin/env bash
# libFuzzer on the MCAP reader and the recording decoder, then on the RSI robot packet scanner
# (tests/fuzz/), ASan + UBSan.
# Usage: scripts/fuzz.sh [SECONDS [RSI_SECONDS]]   (default 60 and 30; CI runs a short bounded
# session, run it long by hand). The corpus is kept in build/fuzz/corpus between runs; crashes go to
# build/fuzz/artifacts and fail the script.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
rsi_seconds="${2:-30}"
scripts/setup.sh
scripts/build.sh release >/dev/null
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz --target mcap_reader_fuzzer rsi_packet_fuzzer >/dev/null
# run_fuzzer NAME LABEL SECONDS MAX_LEN: runs build/fuzz/tests/fuzz/NAME on build/fuzz/<corpus>
# (seeded by the caller), prints the executions and findings, fails on a finding.
run_fuzzer() {
  local name=$1 label=$2 secs=$3 max_len=$4 corpus=$5 artifacts=$6 log=$7 rc execs crashes
  set +e
  "build/fuzz/tests/fuzz/$name" "$corpus" -max_total_time="$secs" -max_len="$max_len" \
    -timeout=10 -rss_limit_mb=2048 -artifact_prefix="$artifacts/" -print_final_stats=1 2>"$log"
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  crashes=$(find "$artifacts" -type f | wc -l)
  echo "$label: ${execs} executions in ${secs} s, corpus $(ls "$corpus" | wc -l) inputs," \
    "findings ${crashes} (${artifacts})"
  if ((rc != 0 || crashes > 0)); then
    tail -40 "$log"
    exit 1
  fi
}

corpus=build/fuzz/corpus
artifacts=build/fuzz/artifacts
mkdir -p "$corpus" "$artifacts"
if [[ -z "$(ls -A "$corpus")" ]]; then
  # Seeds: a short recording (5 cycles), its first half, and an uncompressed-looking prefix.
  build/release/firmware/linetrack run -c config/sim-paper.yaml --duration 0.1 \
    --record "$corpus/seed.mcap" >/dev/null 2>&1
  head -c "$(($(stat -c %s "$corpus/seed.mcap") / 2))" "$corpus/seed.mcap" >"$corpus/seed-half.mcap"
fi
run_fuzzer mcap_reader_fuzzer fuzz "$seconds" 131072 "$corpus" "$artifacts" build/fuzz/last.log

# The RSI scanner, seeded with packets in the published spellings.
corpus=build/fuzz/rsi-corpus
artifacts=build/fuzz/rsi-artifacts
mkdir -p "$corpus" "$artifacts"
if [[ -z "$(ls -A "$corpus")" ]]; then
  printf '%s' '<Rob Type="KUKA"><RIst X="445.0" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><Delay D="0"/><IPOC>4208163</IPOC></Rob>' >"$corpus/krc4"
  printf '%s\n' '<?xml version="1.0"?>' '<Rob TYPE="KUKA">' ' <AIPos A1="1" A2="2" A3="3" A4="4" A5="5" A6="6" />' ' <IPOC> 12 </IPOC>' '</Rob>' >"$corpus/sim"
fi
run_fuzzer rsi_packet_fuzzer "fuzz (RSI packets)" "$rsi_seconds" 8192 "$corpus" "$artifacts" \
  build/fuzz/rsi-last.log
