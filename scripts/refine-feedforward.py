#!/usr/bin/python3
"""Commissioning of the lower level on the simulated cell (docs/feedforward.md, "Refitted on the
task"): `linetrack identify` on the multisine about the start pose, then rounds of recorded runs
of the task on a commissioning line (fixed speeds and time scaling) and `linetrack identify
--from-recording` on them, each round's model driving the next round's runs.

usage: refine-feedforward.py BINARY CONFIG OUT_MODEL [--rounds N] [--set key=value ...]

The commissioning line is none of the lines the tests and the speed sweep judge the model on (the
shipped cable, line C, the kink): a sum of two sines, bends down to about 0.12 m radius. On a real
cell the same two commands do it: `identify`, then `run --record` on a sample line and
`identify --from-recording` (docs/feedforward.md). Prints each round's residuals as the binary
reports them; writes OUT_MODEL (the recordings go to a temporary directory, removed at the end).
"""
import math
import os
import shutil
import subprocess
import sys
import tempfile


def commissioning_line():
    xs = [-0.2 + 0.025 * i for i in range(80)]
    pts = ["[%g, %.6f]" % (x, 0.03 * math.sin(2 * math.pi * x / 0.6) +
                           0.01 * math.sin(2 * math.pi * x / 0.27 + 1.0)) for x in xs]
    return "[" + ", ".join(pts) + "]"


# (set speed m/s, time scaling): the fixed profile where the commissioning line stays within the
# limits, and time scaling at the set speeds it is used at.
RUNS = [(0.5, False), (0.7, False), (1.2, True), (1.6, True)]


def sh(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit("refine-feedforward: %s failed (exit %d):\n%s" % (cmd[1], p.returncode,
                                                                   p.stderr.strip()))
    return p.stdout


def main():
    args = sys.argv[1:]
    if len(args) < 3:
        sys.exit(__doc__)
    binary, config, out = args[0], args[1], os.path.abspath(args[2])
    rounds = 3
    sets = []
    i = 3
    while i < len(args):
        if args[i] == "--rounds" and i + 1 < len(args):
            rounds = int(args[i + 1])
            i += 2
        elif args[i] == "--set" and i + 1 < len(args):
            sets += ["--set", args[i + 1]]
            i += 2
        else:
            sys.exit("refine-feedforward: unknown argument %r\n%s" % (args[i], __doc__))
    tmp = tempfile.mkdtemp(prefix="linetrack-refine-")
    try:
        print("multisine:")
        print(sh([binary, "identify", "-c", config, "--out", out] + sets), end="")
        line = ["--set", "sim.line.points=" + commissioning_line(), "--set", "sim.line.crossings=[]",
                "--set", "sim.line.gaps_m=[]", "--set", "cell.reference.min_bend_radius_m=0.1"]
        for r in range(1, rounds + 1):
            files = []
            for speed, scaled in RUNS:
                f = os.path.join(tmp, "run_%g_%s.mcap" % (speed, "ts" if scaled else "fixed"))
                sh([binary, "run", "-c", config, "--record", f, "--set",
                    "control.feedforward_file=" + out, "--set",
                    "cell.reference.speed_mps=%g" % speed, "--set",
                    "cell.reference.time_scaling=%s" % ("true" if scaled else "false")] + line +
                   sets)
                files.append(f)
            cmd = [binary, "identify", "-c", config, "--out", out, "--set",
                   "control.feedforward_file=" + out] + sets
            for f in files:
                cmd += ["--from-recording", f]
            text = sh(cmd)
            print("round %d:" % r)
            print("\n".join(l for l in text.splitlines() if not l.startswith(tmp)))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
