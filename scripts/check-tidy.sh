#!/usr/bin/env bash
# clang-tidy over the project's sources (naming rules and bug-prone patterns are errors).
set -euo pipefail
cd "$(dirname "$0")/.."
test -f build/release/compile_commands.json || scripts/build.sh release
out=$(run-clang-tidy -p build/release -quiet -j "$(nproc)" \
  "$(pwd)/(control|vision|drivers|rt|firmware|adapt)/.*\.cpp" 2>&1) || { echo "$out"; exit 1; }
if grep -E "(warning|error):" <<<"$out"; then
  exit 1
fi
echo "check-tidy: clean"
