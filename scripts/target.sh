#!/usr/bin/env bash
# The emulated PREEMPT_RT target: Debian's RT kernel in QEMU (TCG), a busybox initramfs with the
# CAN modules, iproute2, can-utils and the project's binaries; runs tests/target/guest-tests.sh
# inside and checks the results on the host (including a vcan0 capture decoded by Wireshark's
# CANopen dissector). Caches the kernel package and its extraction in build/target-cache.
# Usage: scripts/target.sh [OUTDIR]   (exit 0: every target test passed)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
out="${1:-build/target-out}"
cache=build/target-cache
mkdir -p "$cache" "$out"
scripts/build.sh release >/dev/null
cmake --build build/release --target linetrack linetrack-drivesim linetrack-gpio-peer \
  linetrack_alloc_probe_preload >/dev/null

# Kernel: the current PREEMPT_RT image of the release (cached).
kpkg=$(apt-cache depends linux-image-rt-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
kver=${kpkg#linux-image-}
deb=$(ls "$cache"/"${kpkg}"_*.deb 2>/dev/null | head -1 || true)
if [[ -z "$deb" ]]; then
  (cd "$cache" && apt-get download "$kpkg" >/dev/null 2>&1)
  deb=$(ls "$cache"/"${kpkg}"_*.deb | head -1)
fi
kdir="$cache/$kver"
if [[ ! -f "$kdir/boot/vmlinuz-$kver" ]]; then
  rm -rf "$kdir" && mkdir -p "$kdir" && dpkg-deb -x "$deb" "$kdir"
fi
mods="$kdir/lib/modules/$kver/kernel"

# gpio-sim, built once for this kernel (cached).
gsim=$(scripts/gpio-sim-module.sh "$cache" "$kver")

# Initramfs.
ird=$(mktemp -d)
trap 'rm -rf "$ird"' EXIT
mkdir -p "$ird"/{bin,sbin,lib,lib64,proc,sys,dev,tmp,cfg,tests,lib/modules,usr/bin}
cp /bin/busybox "$ird/bin/busybox"
copy_bin() {  # binary and the libraries ldd lists
  cp "$1" "$ird/bin/"
  ldd "$1" | awk '/=> \// {print $3} /^\t\/lib64/ {print $1}' | while read -r lib; do
    mkdir -p "$ird$(dirname "$lib")"
    cp -L "$lib" "$ird$lib"
  done
}
for b in build/release/firmware/linetrack build/release/firmware/linetrack-drivesim \
  build/release/tests/linetrack-gpio-peer \
  "$(command -v ip)" "$(command -v candump)" "$(command -v cansend)"; do
  copy_bin "$b"
done
mkdir -p "$ird/lib64" && cp -L /lib64/ld-linux-x86-64.so.2 "$ird/lib64/"
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko \
  drivers/virtio/virtio.ko drivers/virtio/virtio_ring.ko drivers/virtio/virtio_pci_modern_dev.ko \
  drivers/virtio/virtio_pci_legacy_dev.ko drivers/virtio/virtio_pci.ko drivers/block/virtio_blk.ko \
  fs/configfs/configfs.ko \
  drivers/media/mc/mc.ko drivers/media/v4l2-core/videodev.ko \
  drivers/media/common/videobuf2/videobuf2-common.ko drivers/media/common/videobuf2/videobuf2-v4l2.ko \
  drivers/media/common/videobuf2/videobuf2-memops.ko drivers/media/common/videobuf2/videobuf2-vmalloc.ko \
  drivers/media/common/videobuf2/videobuf2-dma-contig.ko drivers/media/v4l2-core/v4l2-dv-timings.ko \
  drivers/media/common/v4l2-tpg/v4l2-tpg.ko drivers/media/rc/rc-core.ko drivers/media/cec/core/cec.ko \
  drivers/media/test-drivers/vivid/vivid.ko; do
  cp "$mods/$m" "$ird/lib/modules/"
done
cp "$gsim/irq_sim.ko" "$gsim/gpio-sim.ko" "$ird/lib/modules/"
cp -r config/sim-paper.yaml config/sim-fast.yaml config/feedforward "$ird/cfg/"
# LINETRACK_TARGET_INJECT_JUMP=N: a product fault on purpose in the closed loop (the master
# sends one setpoint jump at cycle N, past its own checks): the stage must fail on it.
if [[ -n "${LINETRACK_TARGET_INJECT_JUMP:-}" ]]; then
  echo "--set robot.canopen.fault_injection.setpoint_jump_cycle=$LINETRACK_TARGET_INJECT_JUMP" \
    >"$ird/cfg/closed-loop-extra"
fi
# LINETRACK_TARGET_GUEST: another guest script (development: run one test quickly).
cp "${LINETRACK_TARGET_GUEST:-tests/target/guest-tests.sh}" "$ird/tests/guest-tests.sh"
# The allocation probe, preloaded into the loop runs of the guest (tests/alloc_probe).
cp build/release/tests/liblinetrack_alloc_probe_preload.so "$ird/lib/"
cat >"$ird/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mount -t tmpfs tmp /tmp
for m in can can-raw can-dev vcan virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev \
  virtio_pci virtio_blk configfs irq_sim gpio-sim mc videodev videobuf2-common videobuf2-v4l2 \
  videobuf2-memops videobuf2-vmalloc videobuf2-dma-contig v4l2-dv-timings v4l2-tpg rc-core cec; do
  insmod /lib/modules/$m.ko
done
# vivid: one capture node (/dev/video0, HDMI input) and one output node (/dev/video1, HDMI
# output) whose frames loop back to the capture node.
insmod /lib/modules/vivid.ko n_devs=1 node_types=0x101 num_inputs=1 input_types=0x3 \
  num_outputs=1 output_types=0x1
mount -t configfs none /sys/kernel/config
# Same addresses in every process: QEMU's translated code is then reused from one test process
# to the next (TCG translates per address; a cold process is several times slower).
echo 0 >/proc/sys/kernel/randomize_va_space
ip link set lo up
ip link add dev vcan0 type vcan && ip link set vcan0 up
echo TARGET-BOOTED
sh /tests/guest-tests.sh
echo TARGET-DONE
poweroff -f
INIT
chmod +x "$ird/init"
(cd "$ird" && find . | cpio -o -H newc 2>/dev/null | gzip -1) >"$out/initramfs.cpio.gz"

# Boot (software emulation: a KVM guest hangs here), at most 10 minutes.
start=$(date +%s)
# Results too large for the serial console come back as a tar on a virtio disk.
rm -f "$out/results.img" && truncate -s 64M "$out/results.img"
timeout 600 qemu-system-x86_64 -accel tcg -m 1024 -smp "${LINETRACK_TARGET_SMP:-1}" -kernel "$kdir/boot/vmlinuz-$kver" \
  -initrd "$out/initramfs.cpio.gz" -append "console=ttyS0 panic=-1 quiet" \
  -drive "file=$out/results.img,format=raw,if=virtio" \
  -display none -monitor none -serial stdio -no-reboot -nic none >"$out/console.log" 2>&1 || true
elapsed=$(( $(date +%s) - start ))
tr -d '\r' <"$out/console.log" >"$out/console.txt"
grep -q TARGET-DONE "$out/console.txt" || { tail -30 "$out/console.txt"; echo "target: guest did not finish"; exit 1; }
rm -rf "$out/results" && mkdir -p "$out/results"
tar -xf "$out/results.img" -C "$out/results" 2>/dev/null || true
cp "$out/results/candump.log" "$out/vcan0.candump.log" 2>/dev/null || : >"$out/vcan0.candump.log"
# Wireshark's CANopen dissector (not ours) decodes the capture; candump's own drop reports
# (DROPCOUNT lines, not frames) stay in vcan0.candump.log for the check.
grep -v '^DROPCOUNT' "$out/vcan0.candump.log" >"$out/vcan0.frames.log" || :
tshark -r "$out/vcan0.frames.log" -d can.subdissector,canopen -T fields -E separator=, \
  -e frame.time_epoch -e canopen.function_code -e canopen.node_id -e canopen.sdo.main_idx \
  -e canopen.sdo.sub_idx -e canopen.sdo.cmd 2>/dev/null >"$out/vcan0.fields.csv"
python3 tests/target/check_target.py "$out" "$elapsed"
