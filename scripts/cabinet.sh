#!/usr/bin/env bash
# The emulated cabinet PC: a real Debian bookworm root file system (mmdebstrap, minbase plus
# systemd, udev, the packages' run-time dependencies) booted with systemd as PID 1 under Debian's
# PREEMPT_RT kernel in QEMU (TCG, no NIC). Inside, tests/deploy/guest-deploy.sh installs the
# project's .deb packages with dpkg and exercises the systemd service (user, state directory,
# doctor, SCHED_FIFO/mlock/capabilities seen from /proc, controlled stop, CANopen over vcan0
# against linetrack-drivesim@, the watchdog on a stalled loop, purge); tests/deploy/check_deploy.py
# judges what it printed. Exit 0 only if every check passed.
#
# Usage: scripts/cabinet.sh [OUTDIR]   (default build/cabinet-out; relative to the repository)
#
# Inputs: build/package/*.deb (made with scripts/package.sh --no-build if there are none or any is
# older than the release binaries, config/ or firmware/deploy/; copied at the start, so a later
# rebuild of the packages does not change a run); the RT kernel of
# scripts/target.sh's cache build/target-cache/<kver>/ (downloaded and unpacked as there if
# missing). The root file system is cached in build/cabinet-cache/rootfs-<key>/, the key a hash
# of the sorted package list and of ROOTFS_RECIPE below: a new dependency of the packages makes a
# new one (about 1 min from scratch here, with the download from the host's apt sources; 300 MB,
# 85 MB as the compressed archive).
#
# The guest's root is the initramfs itself (tmpfs): the cached root file system as one cpio
# archive, this run's files (debs, guest script, its unit, the CAN modules, unit masks) as a second
# one concatenated after it; the kernel is started with rdinit=/sbin/init (systemd). Results come
# back on the second serial port (ttyS1 -> OUTDIR/results.log), the console (ttyS0) goes to
# OUTDIR/console.log.
#
# Environment:
#   LINETRACK_CABINET_INJECT=LIST  faults on purpose (comma-separated), to show the checker fails:
#       no-stall   the watchdog test's drop-in omits loop.fault_injection.stall_at_cycle: the
#                  loop never stalls, so "watchdog" must FAIL (Result is not 'watchdog')
#       extra-cap  the test drop-in grants CAP_NET_RAW besides the unit's two capabilities: the
#                  capability checks of the running service must FAIL
#   LINETRACK_CABINET_GUEST=FILE   another guest script (development)
#   LINETRACK_CABINET_TIMEOUT=S    hard limit of the boot (default 900 s)
#   LINETRACK_CABINET_SMP=N        guest CPUs (default 2)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-build/cabinet-out}"
cache=build/cabinet-cache
tcache=build/target-cache
mkdir -p "$out" "$cache" "$tcache"
out=$(cd "$out" && pwd)
t_start=$(date +%s)
log() { echo "cabinet: $*"; }

# 1. The packages, copied: they may be rebuilt while this runs. Made again where any is older
# than what goes into it (the release binaries, config/, firmware/deploy/): a package of an
# earlier build would test that build.
stale=""
for d in build/package/*.deb; do
  [[ -e "$d" ]] || continue
  if [[ -n "$(find build/release/firmware/linetrack build/release/firmware/linetrack-drivesim \
    build/release/firmware/linetrack-robotsim config firmware/deploy -newer "$d" -print -quit \
    2>/dev/null)" ]]; then
    stale="$d"
    break
  fi
done
if [[ -n "$stale" ]]; then
  log "$stale is older than the build or its files: scripts/package.sh --no-build"
  rm -f build/package/*.deb
fi
if ! ls build/package/*.deb >/dev/null 2>&1; then
  log "no packages in build/package: scripts/package.sh --no-build"
  scripts/package.sh --no-build >"$out/package.log" 2>&1 ||
    { tail -20 "$out/package.log"; log "package.sh failed"; exit 1; }
fi
rm -rf "$out/debs" && mkdir -p "$out/debs"
for p in linetrack linetrack-drivesim linetrack-robotsim; do
  d=$(ls build/package/"${p}"_*_amd64.deb 2>/dev/null | head -1 || true)
  [[ -n "$d" ]] || { log "build/package has no ${p}_*_amd64.deb"; exit 1; }
  cp "$d" "$out/debs/"
done
(cd "$out/debs" && sha256sum ./*.deb >SHA256SUMS)

# 2. The kernel: the current PREEMPT_RT image (the same cache as scripts/target.sh).
kpkg=$(apt-cache depends linux-image-rt-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}' || true)
if [[ -z "$kpkg" ]]; then  # no apt lists: the newest kernel already in the cache
  kver=$(ls -d "$tcache"/*-rt-amd64 2>/dev/null | sort -V | tail -1 | xargs -r basename || true)
  [[ -n "$kver" ]] || { log "no linux-image-rt-amd64 in apt's lists and none cached"; exit 1; }
  kpkg=linux-image-$kver
fi
kver=${kpkg#linux-image-}
kdir="$tcache/$kver"
if [[ ! -f "$kdir/boot/vmlinuz-$kver" ]]; then
  deb=$(ls "$tcache"/"${kpkg}"_*.deb 2>/dev/null | head -1 || true)
  if [[ -z "$deb" ]]; then
    (cd "$tcache" && apt-get download "$kpkg" >/dev/null 2>&1)
    deb=$(ls "$tcache"/"${kpkg}"_*.deb | head -1)
  fi
  rm -rf "$kdir" && mkdir -p "$kdir" && dpkg-deb -x "$deb" "$kdir"
fi
kmods="$kdir/lib/modules/$kver"

# 3. The root file system (cached): minbase, systemd as init, what the guest script uses, and the
#    packages' run-time dependencies (their Depends without versions, our own packages left out).
ROOTFS_RECIPE=3  # bump when the mmdebstrap call or its hooks change
base_pkgs="systemd systemd-sysv udev kmod iproute2 adduser procps libcap2-bin can-utils dbus man-db"
deps=$(for d in "$out"/debs/*.deb; do dpkg-deb -f "$d" Depends; echo; done | tr ',' '\n' |
  sed -E 's/\|.*//; s/\(.*\)//; s/^[[:space:]]+//; s/[[:space:]]+$//' | grep -v '^linetrack' | grep -v '^$' || true)
pkgs=$(printf '%s\n' $base_pkgs $deps | LC_ALL=C sort -u)
sources=/etc/apt/sources.list.d/debian.sources
key=$(printf '%s\n' "recipe=$ROOTFS_RECIPE" $pkgs | sha256sum | cut -c1-16)
rdir="$cache/rootfs-$key"
if [[ ! -f "$rdir/base.cpio.zst" ]]; then
  log "building the root file system (key $key): $(echo $pkgs | wc -w) packages + minbase"
  # Only one cached root file system: the others (older package lists) go.
  find "$cache" -mindepth 1 -maxdepth 1 -name 'rootfs-*' ! -name "rootfs-$key" -exec rm -rf {} +
  tmp="$rdir.tmp"
  rm -rf "$tmp" && mkdir -p "$tmp"
  printf '%s\n' $pkgs >"$tmp/packages.txt"
  cp "$sources" "$tmp/sources.list.sources"
  b0=$(date +%s)
  # The host's own apt sources (deb822) as the only mirror: mmdebstrap pastes the file into the
  # chroot's sources and adds no default mirror of its own. Low priority: a build may be running.
  # A fixed machine-id: no first-boot handling in the guest; hostname 'cabinet'.
  if ! nice -n 19 ionice -c 3 mmdebstrap --mode=root --format=directory --variant=minbase \
    --include="$(echo $pkgs | tr ' ' ',')" \
    --customize-hook='echo cabinet >"$1/etc/hostname"' \
    --customize-hook='echo 6c696e65747261636b2d636162696e65 >"$1/etc/machine-id"' \
    --customize-hook='rm -f "$1"/var/cache/apt/archives/*.deb' \
    bookworm "$tmp/rootfs" "$sources" >"$tmp/mmdebstrap.log" 2>&1; then
    tail -30 "$tmp/mmdebstrap.log"
    log "mmdebstrap failed (log: $tmp/mmdebstrap.log)"
    exit 1
  fi
  b1=$(date +%s)
  # One cpio archive of it all (the kernel unpacks it as the guest's root).
  (cd "$tmp/rootfs" && find . -print0 | LC_ALL=C sort -z |
    nice -n 19 cpio --null -o -H newc --quiet | nice -n 19 zstd -q -T1 -6) >"$tmp/base.cpio.zst"
  b2=$(date +%s)
  {
    echo "mmdebstrap_s $((b1 - b0))"
    echo "cpio_s $((b2 - b1))"
    echo "rootfs_kib $(du -sk "$tmp/rootfs" | cut -f1)"
    echo "rootfs_files $(find "$tmp/rootfs" | wc -l)"
    echo "rootfs_packages $(dpkg-query --admindir="$tmp/rootfs/var/lib/dpkg" -W -f='${Package}\n' | wc -l)"
    echo "cpio_zst_kib $(du -k "$tmp/base.cpio.zst" | cut -f1)"
  } >"$tmp/build-stats.txt"
  rm -rf "$rdir" && mv "$tmp" "$rdir"
  log "root file system built: $(tr '\n' ' ' <"$rdir/build-stats.txt")"
else
  log "root file system cached ($rdir)"
fi
cp "$rdir/build-stats.txt" "$out/rootfs-stats.txt"
cp "$rdir/packages.txt" "$out/rootfs-packages.txt"
t_rootfs=$(date +%s)

# 4. This run's files: a second cpio archive unpacked over the first. Real paths only (bookworm
#    has merged /usr: /lib, /bin, /sbin are symlinks, which an archive's directory would replace).
ov=$(mktemp -d)
trap 'rm -rf "$ov"' EXIT
chmod 0755 "$ov"
install -d -m 0755 "$ov/opt/cabinet/debs" "$ov/etc/systemd/system/multi-user.target.wants" \
  "$ov/usr/lib/modules/$kver/kernel"
for top in bin sbin lib lib64; do
  [[ -L "$rdir/rootfs/$top" ]] || { log "/$top of the root file system is not a symlink"; exit 1; }
done
cp "$out"/debs/*.deb "$ov/opt/cabinet/debs/"
install -m 0755 "${LINETRACK_CABINET_GUEST:-tests/deploy/guest-deploy.sh}" "$ov/opt/cabinet/guest-deploy.sh"
printf '%s\n' "${LINETRACK_CABINET_INJECT:-}" >"$ov/opt/cabinet/inject"
# SocketCAN: can, can-raw, can-dev, vcan, with depmod's index (modprobe, and the kernel's own
# request for can-raw when a CAN_RAW socket is opened). V4L2: vivid and what it needs. GPIO:
# configfs and gpio-sim (built out of tree, cached beside the target's).
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko \
  fs/configfs/configfs.ko drivers/media/mc/mc.ko drivers/media/v4l2-core/videodev.ko \
  drivers/media/common/videobuf2/videobuf2-common.ko drivers/media/common/videobuf2/videobuf2-v4l2.ko \
  drivers/media/common/videobuf2/videobuf2-memops.ko drivers/media/common/videobuf2/videobuf2-vmalloc.ko \
  drivers/media/common/videobuf2/videobuf2-dma-contig.ko drivers/media/v4l2-core/v4l2-dv-timings.ko \
  drivers/media/common/v4l2-tpg/v4l2-tpg.ko drivers/media/rc/rc-core.ko drivers/media/cec/core/cec.ko \
  drivers/media/test-drivers/vivid/vivid.ko; do
  install -D -m 0644 "$kmods/kernel/$m" "$ov/usr/lib/modules/$kver/kernel/$m"
done
gsim=$(scripts/gpio-sim-module.sh "$tcache" "$kver")
install -D -m 0644 "$gsim/irq_sim.ko" "$ov/usr/lib/modules/$kver/extra/irq_sim.ko"
install -D -m 0644 "$gsim/gpio-sim.ko" "$ov/usr/lib/modules/$kver/extra/gpio-sim.ko"
cp "$kmods"/modules.order "$kmods"/modules.builtin "$kmods"/modules.builtin.modinfo \
  "$ov/usr/lib/modules/$kver/"
# (depmod -b ROOT looks in ROOT/lib/modules: with ROOT=$ov/usr that is $ov/usr/lib/modules.)
depmod -b "$ov/usr" "$kver"
[[ -s "$ov/usr/lib/modules/$kver/modules.dep" ]] || { log "depmod made no modules.dep"; exit 1; }
# The test unit: after boot, the guest script; its end powers the machine off. It orders itself
# after the units it exercises so that systemd keeps them (and their Result) loaded while the
# script reads them; it starts none of them.
cat >"$ov/etc/systemd/system/cabinet-deploy.service" <<'UNIT'
[Unit]
Description=linetrack deploy test of the emulated cabinet PC
After=linetrack@sim-paper.service linetrack@vcan.service linetrack-drivesim@vcan.service
SuccessAction=poweroff
FailureAction=poweroff

[Service]
Type=simple
ExecStart=/bin/bash /opt/cabinet/guest-deploy.sh
StandardOutput=journal+console
StandardError=journal+console
TimeoutStopSec=10s
UNIT
ln -s ../cabinet-deploy.service "$ov/etc/systemd/system/multi-user.target.wants/cabinet-deploy.service"
# What makes no sense on this machine or slows its boot under TCG: logins on the consoles (ttyS1
# carries the results), apt's and dpkg's timers, the periodic trims, binfmt (needs autofs).
for u in getty.target serial-getty@ttyS0.service serial-getty@ttyS1.service getty@tty1.service \
  systemd-networkd-wait-online.service systemd-timesyncd.service systemd-firstboot.service \
  apt-daily.timer apt-daily-upgrade.timer dpkg-db-backup.timer fstrim.timer e2scrub_all.timer \
  e2scrub_reap.service man-db.timer proc-sys-fs-binfmt_misc.automount systemd-binfmt.service; do
  ln -s /dev/null "$ov/etc/systemd/system/$u"
done
(cd "$ov" && find . -mindepth 1 -print0 | LC_ALL=C sort -z | cpio --null -o -H newc --quiet -R 0:0 |
  zstd -q -T1 -3) >"$out/overlay.cpio.zst"
cat "$rdir/base.cpio.zst" "$out/overlay.cpio.zst" >"$out/initrd.img"
t_assemble=$(date +%s)

# 5. Boot (software emulation: a KVM guest hangs here), with a hard limit. No NIC, ever.
rm -f "$out/console.log" "$out/results.log"
b0=$(date +%s)
rc=0
timeout "${LINETRACK_CABINET_TIMEOUT:-900}" qemu-system-x86_64 -accel tcg -m 2048 \
  -smp "${LINETRACK_CABINET_SMP:-2}" -kernel "$kdir/boot/vmlinuz-$kver" -initrd "$out/initrd.img" \
  -append "console=ttyS0 rdinit=/sbin/init panic=-1 quiet systemd.show_status=1 rd.udev.log_level=3" \
  -display none -monitor none -serial stdio -serial "file:$out/results.log" -nic none -no-reboot \
  </dev/null >"$out/console.log" 2>&1 || rc=$?
b1=$(date +%s)
rm -f "$out/initrd.img"  # 100+ MB, made again by the next run
tr -d '\r' <"$out/console.log" >"$out/console.txt"
[[ -f "$out/results.log" ]] && tr -d '\r' <"$out/results.log" >"$out/results.txt" || : >"$out/results.txt"
{
  echo "host_rootfs_s $((t_rootfs - t_start))"
  echo "host_assemble_s $((t_assemble - t_rootfs))"
  echo "host_boot_to_poweroff_s $((b1 - b0))"
  echo "qemu_exit $rc"
} >"$out/host-timing.txt"
log "guest ran $((b1 - b0)) s (qemu exit $rc)"
python3 tests/deploy/check_deploy.py "$out"
