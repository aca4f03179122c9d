#!/bin/sh
# Runs a command with the allocation probe preloaded and checks what it counted on the loop
# thread (the thread named lt-loop): exactly one such thread, and no allocator call on it.
# Usage: check_loop_allocations.sh PROBE.so [--expect-allocations] [--many-loops] COMMAND...
# With --expect-allocations the check is inverted (the probe's own negative control). With
# --many-loops the command runs several loops one after another (experiment table1: a thread
# per pass and per move): at least one such thread, none of them allocating.
probe=$1
shift
expect=zero
if [ "$1" = --expect-allocations ]; then
  expect=some
  shift
fi
many=no
if [ "$1" = --many-loops ]; then
  many=yes
  shift
fi
report=$(mktemp)
trap 'rm -f "$report"' EXIT
LD_PRELOAD=$probe LINETRACK_ALLOC_REPORT=$report "$@" >/dev/null 2>&1
rc=$?
line=$(grep '^alloc-probe ' "$report" | tail -1)
echo "command exit $rc; $line"
[ -n "$line" ] || { echo "no report: the probe was not loaded"; exit 1; }
value() { echo "$line" | tr ' ' '\n' | sed -n "s/^$1=//p"; }
total=$(($(value malloc) + $(value calloc) + $(value realloc) + $(value memalign) + $(value new)))
threads=$(value threads)
if [ "$expect" = some ]; then
  [ "$total" -gt 0 ] || { echo "FAIL: the probe counted nothing where the program allocates"; exit 1; }
  echo "ok: $total allocations seen on the watched thread"
  exit 0
fi
[ "$rc" -le 1 ] || { echo "FAIL: the command failed"; exit 1; }
if [ "$many" = yes ]; then
  [ "$threads" -ge 1 ] || { echo "FAIL: no thread named lt-loop"; exit 1; }
else
  [ "$threads" = 1 ] || { echo "FAIL: $threads threads named lt-loop (expected 1)"; exit 1; }
fi
[ "$total" = 0 ] && [ "$(value free)" = 0 ] || { echo "FAIL: allocator calls on the loop thread"; exit 1; }
echo "ok: 0 allocator calls on the loop thread ($threads loop threads)"
