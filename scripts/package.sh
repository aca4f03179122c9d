#!/usr/bin/env bash
# Builds the Debian packages from the release build (CPack's DEB generator) into build/package/
# and checks them: dpkg-deb's view of each, lintian (clean, or each override explained in
# firmware/deploy/debian/linetrack.lintian-overrides), systemd-analyze verify of the units.
# Usage: scripts/package.sh [--no-build]
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ "${1:-}" != --no-build ]]; then
  scripts/build.sh release
fi
out=build/package
rm -rf "$out"
mkdir -p "$out"
(cd build/release && cpack -G DEB -B "$PWD/../package" >/dev/null)
rm -rf "$out/_CPack_Packages"
debs=("$out"/*.deb)
for d in "${debs[@]}"; do
  echo "== $(basename "$d")"
  dpkg-deb --info "$d" | sed -n '/Package:/,$p'
  dpkg-deb --contents "$d" | awk '{print "   " $6}' | grep -v '/$' || true
done
# lintian: every tag at warning level or worse fails the package; info tags are shown. The
# package's own overrides (firmware/deploy/debian/linetrack.lintian-overrides) say why.
echo "== lintian"
# (--show-overrides would make lintian 2.116 exit 2 on an override: the file is printed instead.)
lintian --fail-on error,warning --display-info "${debs[@]}" 2>&1 |
  { grep -v 'running with root privileges' || true; }
echo "   overrides:"
sed 's/^/   /' firmware/deploy/debian/linetrack.lintian-overrides
echo "== systemd-analyze verify"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
dpkg-deb -x "$out"/linetrack_*.deb "$tmp"
dpkg-deb -x "$out"/linetrack-drivesim_*.deb "$tmp"
# The units as installed beside this machine's systemd units (the targets they name), the
# instance named after a shipped configuration.
cp -rn /lib/systemd/system/. "$tmp/lib/systemd/system/"
for u in linetrack linetrack-drivesim; do
  cp "$tmp/lib/systemd/system/$u@.service" "$tmp/lib/systemd/system/$u@sim-paper.service"
done
# By unit name inside --root (a path outside it is not checked); it exits 0 on warnings, so any
# output fails. LINETRACK_PACKAGE_INJECT=1: a broken line on purpose (the check must fail).
if [[ "${LINETRACK_PACKAGE_INJECT:-0}" == 1 ]]; then
  sed -i 's/^Type=notify/Type=notifyy/' "$tmp/lib/systemd/system/linetrack@sim-paper.service"
fi
systemd-analyze verify --man=no --root="$tmp" linetrack@sim-paper.service \
  linetrack-drivesim@sim-paper.service 2>&1 | tee "$tmp/verify.log"
if [[ -s "$tmp/verify.log" ]]; then
  echo "package.sh: systemd-analyze verify found problems" >&2
  exit 1
fi
echo "package.sh: ${#debs[@]} packages in $out, lintian clean"
