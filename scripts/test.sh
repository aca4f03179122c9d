#!/usr/bin/env bash
# All tests: set-up, format and clang-tidy checks, release build + ctest, then the ASan/UBSan
# build + ctest. Set LINETRACK_QUICK=1 to skip the sanitizer pass while iterating.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/check-format.sh
scripts/build.sh release
scripts/check-tidy.sh
ctest --preset release -j"$(nproc)"
if [[ "${LINETRACK_QUICK:-0}" != 1 ]]; then
  scripts/build.sh asan
  ctest --preset asan -j"$(nproc)"
  # ThreadSanitizer: the cross-thread primitives (10^7 handoffs each) and the adaptation thread.
  cmake --preset tsan >/dev/null
  cmake --build --preset tsan --target rt_primitives_tests adapt_tests -- -j"$(nproc)"
  LINETRACK_STRESS_HANDOFFS=10000000 TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/rt_primitives_tests
  TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/adapt_tests --gtest_filter='AdaptationThread.*'
fi
echo "test.sh: all tests passed"
