#!/usr/bin/env bash
# gpio-sim (and irq_sim) for Debian's RT kernel KVER, built out of tree once into CACHE/gpio-sim/KVER
# (used by the emulated target and the emulated cabinet PC). gpio-sim is not in Debian's kernels:
# built from Debian's own kernel source (linux-source-6.1) against the RT kernel's headers; irq_sim
# becomes a module of its own; its irq_to_desc() is not exported, generic_handle_irq() does the
# same. Prints the directory holding gpio-sim.ko and irq_sim.ko.
set -euo pipefail
cache=$1
kver=$2
gsim="$cache/gpio-sim/$kver"
if [[ ! -f "$gsim/gpio-sim.ko" || ! -f "$gsim/irq_sim.ko" ]]; then
  rm -rf "$gsim" && mkdir -p "$gsim/src"
  src=$(ls /usr/src/linux-source-6.1.tar.xz)
  tar -xJf "$src" -C "$gsim/src" --wildcards --strip-components=1 \
    '*/drivers/gpio/gpio-sim.c' '*/drivers/gpio/gpiolib.h' '*/kernel/irq/irq_sim.c'
  cp "$gsim/src/drivers/gpio/gpio-sim.c" "$gsim/src/drivers/gpio/gpiolib.h" "$gsim/"
  sed -e 's/handle_simple_irq(irq_to_desc(irqnum))/generic_handle_irq(irqnum)/' \
    "$gsim/src/kernel/irq/irq_sim.c" >"$gsim/irq_sim.c"
  grep -q 'generic_handle_irq(irqnum)' "$gsim/irq_sim.c" || { echo "gpio-sim: irq_sim.c patch failed" >&2; exit 1; }
  printf '\n#include <linux/module.h>\nMODULE_LICENSE("GPL");\n' >>"$gsim/irq_sim.c"
  printf 'obj-m += irq_sim.o gpio-sim.o\n' >"$gsim/Kbuild"
  make -C "/usr/src/linux-headers-$kver" M="$(cd "$gsim" && pwd)" modules >"$gsim/build.log" 2>&1 ||
    { tail -20 "$gsim/build.log" >&2; echo "gpio-sim: building failed" >&2; exit 1; }
fi
echo "$gsim"
