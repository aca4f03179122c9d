#!/usr/bin/python3
"""Speed sweep (scripts/bench.sh, section 7): set speeds 0.3 .. 2.0 m/s on both shipped configs
and three lines (the shipped cable, line C of the Table 1 tests, a line with a 25-degree kink),
the fixed speed profile and time scaling, each run on the virtual clock. Prints a markdown
report; writes the figure of speed and path error along the path.

usage: speed-sweep.py BINARY OUT_DIR [--quick]
Every figure printed is measured by a run of this script; "not measured" where a run gives none.
"""
import json
import math
import os
import subprocess
import sys

import speed_bound  # beside this script

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Line C of tests/adapt/table1_test.cpp: bends of opposite sign down to ~100 mm radius.
LINE_C = ("[[-0.2, 0.0], [-0.15, 0.0], [-0.1, 0.0], [-0.05, 0.0], [0.0, 0.0], [0.05, 0.0], "
          "[0.1, 0.0], [0.15, -5e-05], [0.2, 0.00168], [0.25, 0.01066], [0.3, 0.02567], "
          "[0.35, 0.03194], [0.4, 0.01564], [0.45, -0.015], [0.5, -0.04162], [0.55, -0.0495], "
          "[0.6, -0.03466], [0.65, -0.00632], [0.7, 0.0195], [0.75, 0.03064], [0.8, 0.02598], "
          "[0.85, 0.01436], [0.9, 0.00648], [0.95, 0.00632], [1.0, 0.00868], [1.05, 0.0045], "
          "[1.1, -0.01034], [1.15, -0.03], [1.2, -0.04162], [1.25, -0.0345], [1.3, -0.00868], "
          "[1.35, 0.02368], [1.4, 0.04548], [1.45, 0.04564], [1.5, 0.02598], [1.55, -0.00064], "
          "[1.6, -0.0195], [1.65, -0.02368], [1.7, -0.0173], [1.75, -0.0105]]")


def kink_line():
    """Straight at -12.5 degrees to the path until x = 0.6 m, at +12.5 degrees after: one
    25-degree slope discontinuity (knots 2 mm apart around it, so that the natural spline the
    simulator draws through them turns within a few mm)."""
    t = math.tan(math.radians(12.5))
    xs = [-0.2 + 0.05 * i for i in range(16)]
    xs += [0.56, 0.57, 0.58, 0.59, 0.594, 0.596, 0.598, 0.6, 0.602, 0.604, 0.606, 0.61, 0.62,
           0.63, 0.64]
    xs += [0.65 + 0.05 * i for i in range(23)]
    xs = sorted(set(round(x, 4) for x in xs))
    y = [(-t * x if x < 0.6 else -t * 0.6 + t * (x - 0.6)) for x in xs]
    return "[" + ", ".join("[%g, %.6f]" % (x, v) for x, v in zip(xs, y)) + "]"


# The tightest bend each line has, given to the plan as the cell's specification
# (cell.reference.min_bend_radius_m): what an integrator states for his cable. The kink has a
# corner: 0.012 m is the bend the shipped local fit (control.smoothing_halfwidth_m 0.008, a
# tricube-weighted quadratic through points 1.35 mm apart) makes of a 25-degree corner (11.4 mm
# radius at most, computed from the ideal corner), what an integrator states for a seam with
# corners of up to 25 degrees.
LINES = {
    "shipped": ([], 0.14),
    "C": (["sim.line.points=" + LINE_C, "sim.line.crossings=[]", "sim.line.gaps_m=[]"], 0.1),
    "kink": (["sim.line.points=" + kink_line(), "sim.line.crossings=[]", "sim.line.gaps_m=[]"],
             0.012),
}
# 0.05 m/s apart where the fixed profile leaves the limits on the shipped lines, so that the best
# fixed speed within them is not missed between two coarse steps.
SPEEDS = [0.3, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]


def run(binary, config, sets, csv=None, passes=1):
    cmd = [binary, "run", "-c", os.path.join(ROOT, "config", config + ".yaml"), "--json"]
    if passes > 1:
        cmd += ["--passes", str(passes)]
    for s in sets:
        cmd += ["--set", s]
    if csv:
        cmd += ["--csv", csv]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode not in (0, 1):
        return {"error": (p.stderr.strip().splitlines() or ["exit %d" % p.returncode])[-1]}
    try:
        if passes > 1:
            return json.loads(p.stdout)  # one document over several lines: {"passes": [...]}
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"error": p.stderr.strip()[-200:]}


def fmt(v, digits=3):
    return "not measured" if v is None else ("%.*f" % (digits, v))


def sets_for(line, speed, scaled):
    extra, radius = LINES[line]
    return extra + [
        "cell.reference.speed_mps=%g" % speed,
        "cell.reference.time_scaling=%s" % ("true" if scaled else "false"),
        "cell.reference.min_bend_radius_m=%g" % radius,
        "evaluation.window=motion",
    ]


def main():
    binary, out = sys.argv[1], sys.argv[2]
    quick = "--quick" in sys.argv
    speeds = [0.7, 1.6] if quick else SPEEDS
    os.makedirs(out, exist_ok=True)
    results = {}
    print("| config | line | set m/s | profile | end | mean mm | max mm | limited | traverse s "
          "| plan mean m/s | plan max m/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for config in ("sim-paper", "sim-fast"):
        for line in LINES:
            for speed in speeds:
                for scaled in (False, True):
                    j = run(binary, config, sets_for(line, speed, scaled))
                    results[(config, line, speed, scaled)] = j
                    prof = "time scaling" if scaled else "fixed"
                    if "error" in j:
                        print("| %s | %s | %g | %s | refused: %s | | | | | | |"
                              % (config, line, speed, prof, j["error"].replace("|", "/")))
                        continue
                    print("| %s | %s | %g | %s | %s | %s | %s | %d | %s | %s | %s |" % (
                        config, line, speed, prof, j["end"]["reason"],
                        fmt(j.get("mean_path_error_mm")), fmt(j.get("max_path_error_mm")),
                        j["setpoints_limited"], fmt(j.get("traverse_s")),
                        fmt(j.get("mean_plan_speed_mps")), fmt(j.get("max_plan_speed_mps"))))
    print()
    # The best fixed speed within the limits (no limited setpoint, completed: the shortest
    # traverse among those) and the fastest fixed speed within the limits at <= 0.1 mm mean path
    # error (the accuracy), against time scaling at 1.6 m/s, per config and line.
    print("| config | line | best fixed within the limits: speed, traverse s, mean mm | "
          "fastest fixed within the limits at <= 0.1 mm mean: speed, traverse s | time scaling "
          "at 1.6 m/s: traverse s | mean mm | max mm | limited | best fixed / scaled | "
          "fixed at <= 0.1 mm / scaled |")
    print("|---|---|---|---|---|---|---|---|---|---|")

    def within(j):
        return ("error" not in j and j["setpoints_limited"] == 0
                and j["end"]["reason"] == "completed" and j.get("traverse_s"))

    for config in ("sim-paper", "sim-fast"):
        for line in LINES:
            ok = [(speed, results[(config, line, speed, False)]) for speed in speeds
                  if within(results[(config, line, speed, False)])]
            best = min(ok, key=lambda b: b[1]["traverse_s"]) if ok else None
            accurate = [b for b in ok if b[1].get("mean_path_error_mm", 1e9) <= 0.1]
            acc = min(accurate, key=lambda b: b[1]["traverse_s"]) if accurate else None
            ts = results.get((config, line, 1.6, True), {"error": "not run"})
            if "error" in ts:
                continue

            def ratio(b):
                if b is None or not ts.get("traverse_s"):
                    return "not measured"
                return fmt(b[1]["traverse_s"] / ts["traverse_s"], 2)

            print("| %s | %s | %s | %s | %s | %s | %s | %d | %s | %s |" % (
                config, line,
                "none" if best is None else "%g m/s, %s s, %s" % (
                    best[0], fmt(best[1]["traverse_s"]), fmt(best[1].get("mean_path_error_mm"))),
                "none" if acc is None else "%g m/s, %s s" % (acc[0], fmt(acc[1]["traverse_s"])),
                fmt(ts.get("traverse_s")), fmt(ts.get("mean_path_error_mm")),
                fmt(ts.get("max_path_error_mm")), ts["setpoints_limited"], ratio(best),
                ratio(acc)))
    print()
    # The lower level's share, its peer run here: sim-fast's coupled model refitted on the task
    # (shipped; scripts/refine-feedforward.py) against the model per joint identified on the
    # multisine alone (sim-fast-mujoco-per-joint.yaml, shipped before it), same runs otherwise.
    per_joint = ["control.feedforward_file=feedforward/sim-fast-mujoco-per-joint.yaml",
                 "identify.future_taps=16", "identify.cross_taps=0"]
    print("The lower level on sim-fast: the coupled model refitted on the task (shipped) and the "
          "model per joint identified on the multisine alone (its peer), mean / max path error "
          "mm, limited setpoints, traverse s:")
    print()
    print("| line | profile | coupled, refitted | per joint, multisine | per joint / coupled "
          "(mean) |")
    print("|---|---|---|---|---|")
    for line in LINES:
        for speed, scaled in ((0.7, False), (0.9, False), (1.6, True)):
            prof = ("time scaling, set %g" if scaled else "fixed %g") % speed
            c = results.get(("sim-fast", line, speed, scaled)) or run(
                binary, "sim-fast", sets_for(line, speed, scaled))
            o = run(binary, "sim-fast", sets_for(line, speed, scaled) + per_joint)
            cells = []
            for j in (c, o):
                cells.append("refused" if "error" in j else "%s / %s, %d, %s s" % (
                    fmt(j.get("mean_path_error_mm")), fmt(j.get("max_path_error_mm")),
                    j["setpoints_limited"], fmt(j.get("traverse_s"))))
            r = ("not measured" if "error" in c or "error" in o or not c.get("mean_path_error_mm")
                 else fmt(o["mean_path_error_mm"] / c["mean_path_error_mm"], 2))
            print("| %s | %s | %s | %s | %s |" % (line, prof, cells[0], cells[1], r))
    print()
    # The plan's settings on sim-fast's shipped line at a set 1.6 m/s (the shipped ones first):
    # what a faster plan costs in path error, against the best fixed speed within the limits.
    fixed_best = min([results[("sim-fast", "shipped", sp, False)] for sp in speeds
                      if within(results[("sim-fast", "shipped", sp, False)])],
                     key=lambda j: j["traverse_s"], default=None)
    print("The plan's settings (sim-fast, shipped line, time scaling at a set 1.6 m/s; "
          "cell.reference.*), against the best fixed speed within the limits (%s s):" %
          (fmt(fixed_best["traverse_s"]) if fixed_best else "none"))
    print()
    print("| limit_fraction | brake_fraction | jerk_mps3 | mean mm | max mm | limited | traverse s "
          "| best fixed / scaled |")
    print("|---|---|---|---|---|---|---|---|")
    for lf, bf, jerk in ((0.6, 0.5, 30), (0.8, 0.5, 100), (1.0, 0.5, 100), (0.8, 0.9, 100),
                         (1.0, 0.7, 100), (1.0, 0.9, 100)):
        j = run(binary, "sim-fast", sets_for("shipped", 1.6, True) + [
            "cell.reference.limit_fraction=%g" % lf, "cell.reference.brake_fraction=%g" % bf,
            "cell.reference.jerk_mps3=%g" % jerk])
        if "error" in j:
            print("| %g | %g | %g | refused | | | | |" % (lf, bf, jerk))
            continue
        print("| %g | %g | %g | %s | %s | %d | %s | %s |" % (
            lf, bf, jerk, fmt(j.get("mean_path_error_mm")), fmt(j.get("max_path_error_mm")),
            j["setpoints_limited"], fmt(j.get("traverse_s")),
            fmt(fixed_best["traverse_s"] / j["traverse_s"], 2)
            if fixed_best and j.get("traverse_s") else "not measured"))
    print()
    # The adaptive feedforward (adapt.feedforward, docs/feedforward.md) over passes on the 4 ms
    # cell's shipped line: time scaling at 1.6 m/s and, its peer, the best fixed speed found
    # above, each pass's figures.
    fast = [(speed, results[("sim-fast", "shipped", speed, False)]) for speed in speeds
            if within(results[("sim-fast", "shipped", speed, False)])]
    if fast:
        best_speed = min(fast, key=lambda b: b[1]["traverse_s"])[0]
        # The coupled model's 60 weights a joint need 2.5 s parts of the window, with the breaks
    # between passes more.
        adapt = ["adapt.feedforward.enabled=true", "adapt.feedforward.window_s=6",
                 "adapt.feedforward.holdout_fraction=0.5", "adapt.feedforward.update_every_s=3"]
        print("The adaptive feedforward over 6 passes (sim-fast, shipped line, the coupled model; "
              "window 6 s, hold-out half, a refit every 3 s), each pass:")
        print()
        print("| profile | pass | mean mm | max mm | limited | traverse s |")
        print("|---|---|---|---|---|---|")
        for label, speed, scaled in (("time scaling, set 1.6 m/s", 1.6, True),
                                     ("fixed %g m/s" % best_speed, best_speed, False)):
            j = run(binary, "sim-fast", sets_for("shipped", speed, scaled) + adapt,
                    passes=6)
            if "error" in j:
                print("| %s | refused: %s | | | | |" % (label, j["error"].replace("|", "/")))
                continue
            for n, p in enumerate(j.get("passes", []), 1):
                print("| %s | %d | %s | %s | %d | %s |" % (
                    label, n, fmt(p.get("mean_path_error_mm")), fmt(p.get("max_path_error_mm")),
                    p["setpoints_limited"], fmt(p.get("traverse_s"))))
        print()
    # The figure: speed and path error along the shipped line on the 4 ms cell, set 1.6 m/s
    # with time scaling, and the fixed profile at 1.6 (beyond the arm) and at the best fixed
    # speed within the limits found above.
    best_fixed_speed = next((sp for sp in speeds if fixed_best is not None
                             and results[("sim-fast", "shipped", sp, False)] is fixed_best), 0.85)
    runs = [("time scaling, set 1.6 m/s", 1.6, True), ("fixed 1.6 m/s", 1.6, False),
            ("fixed %g m/s" % best_fixed_speed, best_fixed_speed, False)]
    series = []
    for label, speed, scaled in runs:
        csv = os.path.join(out, "sweep_%s_%g.csv" % ("scaled" if scaled else "fixed", speed))
        run(binary, "sim-fast", sets_for("shipped", speed, scaled), csv)
        series.append((label, csv))
    # How fast any plan could be (scripts/speed_bound.py): bounds from each line's desired
    # joints, against which the measured factors above are to be read.
    print("How fast any plan could be (scripts/speed_bound.py; computed from the desired joints "
          "of a fixed 0.5 m/s run over each line, not flown): the tightest bend's speed (the "
          "best fixed speed, were the profile exact), the highest speed a plan that sees only "
          "the camera's view could brake from in time, the traverse at the fixed bend speed, "
          "of that view-limited plan and of a plan that knows the whole line (all without the "
          "jerk limit), and the factors fixed / view-limited and fixed / oracle:")
    print()
    print("| config | line | bend m/s | view-limited cap m/s | fixed s | view-limited s | "
          "oracle s | fixed / view-limited | fixed / oracle |")
    print("|---|---|---|---|---|---|---|---|---|")
    for config in ("sim-paper", "sim-fast"):
        for line in ("shipped", "C"):
            csv = os.path.join(out, "desired_%s_%s.csv" % (config, line))
            j = run(binary, config, sets_for(line, 0.5, False), csv)
            if "error" in j:
                print("| %s | %s | refused: %s | | | | | | |" % (config, line, j["error"]))
                continue
            b = speed_bound.bound(os.path.join(ROOT, "config", config + ".yaml"), csv)
            print("| %s | %s | %.3f | %.3f | %.3f | %.3f | %.3f | %.3f | %.3f |" % (
                config, line, b["bend_mps"], b["cap_mps"], b["fixed_s"], b["view_limited_s"],
                b["oracle_s"], b["fixed_s"] / b["view_limited_s"], b["fixed_s"] / b["oracle_s"]))
    print()
    png = os.path.join(out, "speed-sweep.png")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        for label, csv in series:
            along, err, speed = [], [], []
            prev = None
            with open(csv) as f:
                head = f.readline().strip().split(",")
                ia, ie, it = head.index("along_m"), head.index("path_error_mm"), head.index("t_s")
                for row in f:
                    c = row.strip().split(",")
                    a, e, t = float(c[ia]), float(c[ie]), float(c[it])
                    if prev is not None and t > prev[1]:
                        along.append(a)
                        speed.append((a - prev[0]) / (t - prev[1]))
                        err.append(e)
                    prev = (a, t)
            ax1.plot(along, speed, label=label)
            ax2.plot(along, err, label=label)
        ax1.set_ylabel("plan speed (m/s)")
        ax2.set_ylabel("path error (mm)")
        ax2.set_xlabel("along the path (m)")
        ax2.set_ylim(-2, 2)
        ax1.legend(fontsize=8)
        ax1.set_title("sim-fast, shipped line: speed and path error along the path")
        fig.tight_layout()
        fig.savefig(png, dpi=110)
        print("Figure: `%s` (path error clipped to +-2 mm)." % png)
    except ImportError:
        print("Figure: not drawn (python3-matplotlib missing).")


if __name__ == "__main__":
    main()
