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
fi
echo "test.sh: all tests passed"
