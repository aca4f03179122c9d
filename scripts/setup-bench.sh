#!/usr/bin/env bash
# Packages the benchmarks need beyond scripts/setup.sh: the peers (ViSP, OpenCV) and the
# latency tools (cyclictest from rt-tests, stress-ng), GNU time (whole-command wall time and peak
# memory), PyYAML (scripts/speed_bound.py reads the config). Idempotent. Not needed by the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
packages=(libvisp-dev libopencv-dev rt-tests stress-ng time python3-yaml)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
((${#missing[@]} == 0)) && exit 0
echo "setup-bench.sh: installing ${missing[*]}" >&2
sudo_cmd=()
[[ $(id -u) -ne 0 ]] && sudo_cmd=(sudo)
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -q
"${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
