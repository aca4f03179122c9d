#!/usr/bin/env bash
# Repeats the timing-sensitive tests and reports each run: pass/fail, duration and what the
# GigE path dropped. Not part of scripts/test.sh (it takes long); the evidence for "passes
# every time". Usage:
#   scripts/soak.sh [--gige N] [--target N] [--stress CPUS]
# --stress runs `stress-ng --cpu CPUS` beside the runs (installed by scripts/setup-bench.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
gige=20
target=0
stress=0
while (($#)); do
  case "$1" in
    --gige) gige=$2; shift 2 ;;
    --target) target=$2; shift 2 ;;
    --stress) stress=$2; shift 2 ;;
    *) echo "soak.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
scripts/build.sh release >/dev/null
stress_pid=
if ((stress > 0)); then
  stress-ng --cpu "$stress" --quiet &
  stress_pid=$!
  trap 'kill $stress_pid 2>/dev/null || true' EXIT
fi
fails=0
keep=build/soak-logs  # the whole output of every failed run, for the post-mortem
mkdir -p "$keep"
for ((i = 1; i <= gige; i++)); do
  log=$(mktemp)
  t0=$(date +%s.%N)
  if ctest --preset release -R '^firmware.aravis_loop$' --output-on-failure -V >"$log" 2>&1; then
    r=pass
  else
    r=FAIL
    fails=$((fails + 1))
  fi
  t1=$(date +%s.%N)
  # The loop test prints one "camera:" line per run: frames used, rejected by stamp, misassociated.
  drops=$(grep -o '[0-9]* stamp-rejected; [0-9]* misassociated' "$log" | tr '\n' ',' | sed 's/,$//')
  # Runs whose tracking was not judged (the emulated camera or the loop disturbed by load).
  unjudged=$(grep -c 'tracking not judged' "$log" || true)
  printf 'gige %2d: %s in %5.1f s; per run: %s; tracking not judged in %s runs\n' "$i" "$r" \
    "$(awk -v a="$t0" -v b="$t1" 'BEGIN {print b - a}')" "$drops" "$unjudged"
  if [[ $r != pass ]]; then
    grep -E 'Failure|Expected|actual' "$log" | head -10
    cp "$log" "$keep/gige-$i.log" && echo "  whole output: $keep/gige-$i.log"
  fi
  rm -f "$log"
done
for ((i = 1; i <= target; i++)); do
  log=$(mktemp)
  t0=$(date +%s.%N)
  if ctest --preset release -L target --output-on-failure >"$log" 2>&1; then r=pass; else
    r=FAIL
    fails=$((fails + 1))
  fi
  t1=$(date +%s.%N)
  printf 'target %d: %s in %5.1f s\n' "$i" "$r" "$(awk -v a="$t0" -v b="$t1" 'BEGIN {print b - a}')"
  if [[ $r != pass ]]; then
    grep -E 'FAIL' "$log" | head -20
    cp "$log" "$keep/target-$i.log" && echo "  whole output: $keep/target-$i.log"
  fi
  rm -f "$log"
done
echo "soak.sh: $fails failed"
((fails == 0))
