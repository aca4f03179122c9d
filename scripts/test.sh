#!/usr/bin/env bash
# All tests: set-up, format and clang-tidy checks, release build + ctest, then the ASan/UBSan
# build + ctest, the ThreadSanitizer stress tests and a short fuzzing session. Set LINETRACK_QUICK=1 to skip the sanitizer pass while iterating.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/check-format.sh
scripts/build.sh release
scripts/check-tidy.sh
# The Debian packages from this build: lintian and systemd-analyze verify (docs/deploy.md).
scripts/package.sh --no-build
ctest --preset release -j"$(nproc)" -LE "target|deploy"
# The emulated PREEMPT_RT target (QEMU TCG, scripts/target.sh): CANopen over vcan0, the GPIO
# trigger on gpio-sim. Alone, after the parallel tests: host load stalls the emulator. On a
# terminal a progress line counts the guest's results as they come (nothing when piped).
console=build/release/target-out/console.log
rm -f "$console"
if [[ -t 2 ]]; then
  log=$(mktemp)
  ctest --preset release -L target --output-on-failure >"$log" 2>&1 &
  pid=$!
  t0=$(date +%s)
  while kill -0 "$pid" 2>/dev/null; do
    n=$(grep -c TARGET-RESULT "$console" 2>/dev/null || true)
    printf '\r\033[Ktarget stage: %d s, %s guest results so far' "$(($(date +%s) - t0))" "${n:-0}" >&2
    sleep 1
  done
  printf '\r\033[K' >&2
  rc=0
  wait "$pid" || rc=$?
  cat "$log"
  rm -f "$log"
  ((rc == 0))
else
  ctest --preset release -L target --output-on-failure
fi
# The emulated cabinet PC (scripts/cabinet.sh, docs/deploy.md): the packages installed with dpkg
# in a Debian root file system booted with systemd under the RT kernel, the service exercised
# (user, capabilities, SCHED_FIFO and mlock from /proc, stop, CANopen, the watchdog), purged.
# Alone, like the target stage.
ctest --preset release -L deploy --output-on-failure
if [[ "${LINETRACK_QUICK:-0}" != 1 ]]; then
  scripts/build.sh asan
  # Without the wall-clock loops against a peer process (label wallclock: RSI against the
  # controller simulator, the GigE loop): instrumented, the 4 ms cycle's compute reaches the
  # period here (p99 ~4.0 ms measured, 2026-12-19), and what they check is the timing the
  # release pass runs them for. Their drivers' own tests (RsiRobot.*) stay in this pass.
  ctest --preset asan -j"$(nproc)" -LE "target|deploy|wallclock"
  # ThreadSanitizer: the cross-thread primitives (10^7 handoffs each), the adaptation thread, the
  # recorder, and the RSI driver's set-up thread (its hand-over, the park between loops, the
  # IPOC mapping's publication).
  cmake --preset tsan >/dev/null
  cmake --build --preset tsan --target rt_primitives_tests adapt_tests firmware_recorder_tests \
    drivers_tests -- -j"$(nproc)"
  LINETRACK_STRESS_HANDOFFS=10000000 TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/rt_primitives_tests
  TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/adapt_tests --gtest_filter='AdaptationThread.*'
  TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/firmware_recorder_tests
  TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/drivers_tests --gtest_filter='RsiRobot.*'
  # A short bounded libFuzzer session on the recording reader (run it long by hand).
  scripts/fuzz.sh "${LINETRACK_FUZZ_SECONDS:-60}"
fi
echo "test.sh: all tests passed"
