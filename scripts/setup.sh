#!/usr/bin/env bash
# Installs every Debian package the build and the tests need. Idempotent: when all packages
# are present it does nothing (no apt-get update, no network).
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git
  clang-format clang-tidy
  libeigen3-dev libspdlog-dev libfmt-dev libyaml-cpp-dev libcli11-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  python3 python3-matplotlib
  libzstd-dev libdeflate-dev
  libpugixml-dev libnl-route-3-dev libwebsocketpp-dev libasio-dev libmujoco-dev libqhull-dev
  libsystemd-dev help2man lintian mmdebstrap
  clang-14 libfuzzer-14-dev libclang-rt-14-dev
  nodejs
  qemu-system-x86 busybox-static can-utils kmod cpio tshark
  libgpiod-dev gpiod linux-source-6.1 linux-headers-rt-amd64
  libaravis-dev aravis-tools libusb-1.0-0-dev
  stress-ng
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

# Debian's nodejs comes without npm (NodeSource's includes it).
if ! command -v npm >/dev/null 2>&1 && ! dpkg-query -W -f='${Status}' npm 2>/dev/null | grep -q "install ok installed"; then
  missing+=(npm)
fi

if ((${#missing[@]} > 0)); then
  echo "setup.sh: installing ${missing[*]}" >&2
  sudo_cmd=()
  if [[ $(id -u) -ne 0 ]]; then
    sudo_cmd=(sudo)
  fi
  export DEBIAN_FRONTEND=noninteractive
  "${sudo_cmd[@]}" apt-get update -q
  "${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# Foxglove's own tools for the tests, from the npm registry, pinned by each package-lock.json and
# redone only when a lock changes: the independent MCAP reader of the recording tests (@mcap/core
# and the ros2msg decoder) and the live view's client (@foxglove/ws-protocol over ws).
for node_dir in "$(dirname "$0")/../tests/firmware/mcap_node" "$(dirname "$0")/../tests/firmware/live_node"; do
  if ! cmp -s "$node_dir/package-lock.json" "$node_dir/node_modules/.linetrack-lock"; then
    echo "setup.sh: npm ci in ${node_dir#*/../}" >&2
    (cd "$node_dir" && npm ci --no-audit --no-fund --loglevel=error &&
      cp package-lock.json node_modules/.linetrack-lock)
  fi
done
