#!/usr/bin/python3
"""The fastest traverse a speed plan could reach on a line, computed from a run's desired joints
(scripts/bench.sh section 7, docs/speed.md "How fast any plan could be").

usage: speed_bound.py CONFIG RUN_CSV

RUN_CSV is `linetrack run --csv` of a run over the line (its q_des columns along along_m: the
joints the upper level wanted there; any run that followed the line will do). From them, on a
2 mm grid smoothed over 4 mm (the finite differences of a measured line are otherwise noise):
each point's speed limit at constant speed (every joint within its velocity and acceleration
limit, the real limits: limit_fraction 1), then
  - the oracle: a plan that knows the whole line, accelerating and braking at
    cell.reference.accel_mps2 between those limits, no jerk limit;
  - the view-limited plan: the same, but it may never be faster than it can brake, within what
    the camera sees ahead less what it has committed (the feedforward's future taps + 1 and the
    camera's latency, at its speed), to the speed of the tightest bend the line has (given the
    plan as if it knew it: the most it could know). The camera's view ahead is the image's half
    height on the plane, the brake the most the config allows (brake_fraction 0.95);
  - the fixed profile at that tightest bend's speed, ramped at accel_mps2 (the best fixed speed
    within the limits, were the profile exact).
All three ignore the jerk limit and the feedforward's amplification, and the view-limited plan
knows the tightest bend: bounds, each faster than a real plan of its kind. Prints them and the
ratios; nothing here is measured but the desired joints.
"""
import math
import sys

import yaml  # python3-yaml (scripts/setup-bench.sh)

GRID_M = 0.002
SMOOTH_M = 0.004


def read_config(path):
    with open(path) as f:
        return yaml.safe_load(f)


def value(config, key):
    """config's value at the dotted @p key; the keys used here are in every shipped config (no
    defaults copied from the schema: a config without one is refused, naming it)."""
    node = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            sys.exit("speed_bound: the config has no %s" % key)
        node = node[part]
    return node


def desired_path(csv_path):
    along, q = [], []
    with open(csv_path) as f:
        head = f.readline().strip().split(",")
        s_col = head.index("along_m")
        q_cols = [head.index("q_des%d_rad" % j) for j in range(1, 7)]
        for row in f:
            v = row.strip().split(",")
            s = float(v[s_col])
            if not along or s > along[-1] + 1e-6:  # moving forward only
                along.append(s)
                q.append([float(v[c]) for c in q_cols])
    return along, q


def resample(along, q):
    grid = []
    s, k = along[0], 0
    while s <= along[-1]:
        while k + 1 < len(along) and along[k + 1] < s:
            k += 1
        k1 = min(k + 1, len(along) - 1)
        w = 0.0 if k1 == k else (s - along[k]) / (along[k1] - along[k])
        grid.append([(1 - w) * a + w * b for a, b in zip(q[k], q[k1])])
        s += GRID_M
    # Gaussian smoothing, edges held.
    half = int(round(3 * SMOOTH_M / GRID_M))
    kernel = [math.exp(-0.5 * (i * GRID_M / SMOOTH_M) ** 2) for i in range(-half, half + 1)]
    total = sum(kernel)
    out = []
    for i in range(len(grid)):
        acc = [0.0] * 6
        for j, w in enumerate(kernel):
            p = grid[min(max(i + j - half, 0), len(grid) - 1)]
            for n in range(6):
                acc[n] += w * p[n]
        out.append([a / total for a in acc])
    return out


def limits_along(q, vmax, amax):
    lim = []
    for i in range(1, len(q) - 1):
        v = float("inf")
        for j in range(6):
            d1 = (q[i + 1][j] - q[i - 1][j]) / (2 * GRID_M)
            d2 = (q[i + 1][j] - 2 * q[i][j] + q[i - 1][j]) / GRID_M ** 2
            if abs(d1) > 1e-12:
                v = min(v, vmax[j] / abs(d1))
            if abs(d2) > 1e-12:
                v = min(v, math.sqrt(amax[j] / abs(d2)))
        lim.append(v)
    return [lim[0]] + lim + [lim[-1]]


def traverse(limit, accel):
    """Forward and backward passes at accel from rest to rest: the time-optimal profile under
    the limit curve with a bounded along-path acceleration (TOPP on a grid, no jerk limit)."""
    v = list(limit)
    v[0] = v[-1] = 0.0
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * accel * GRID_M))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * accel * GRID_M))
    return sum(2 * GRID_M / (a + b) for a, b in zip(v, v[1:]) if a + b > 0)


def bound(config_path, csv_path):
    c = read_config(config_path)
    vmax = [float(x) for x in value(c, "robot.limits.velocity_rad_s")]
    amax = [float(x) for x in value(c, "robot.limits.acceleration_rad_s2")]
    accel = float(value(c, "cell.reference.accel_mps2"))
    period = float(value(c, "loop.period_s"))
    height = float(value(c, "camera.height_px"))
    focal = float(value(c, "camera.focal_length_px")[1])
    latency = float(value(c, "camera.latency_steps"))
    taps = float(value(c, "identify.future_taps"))
    camera_z = (float(value(c, "cell.reference.tcp_height_m")) +
                float(value(c, "robot.tool.flange_to_tcp_m")[2]) -
                float(value(c, "robot.camera_mount.flange_to_camera_m")[2]))
    view = 0.5 * height * camera_z / focal
    committed_s = (taps + 1 + latency) * period
    brake = 0.95 * accel
    along, q = desired_path(csv_path)
    grid = resample(along, q)
    limit = limits_along(grid, vmax, amax)
    edge = int(0.02 / GRID_M)  # the run-in and run-out, where the arm stands
    bend = min(limit[edge:-edge])
    # The highest speed from which braking within the view less the committed distance reaches
    # the tightest bend's speed: v^2 = bend^2 + 2 brake (view - committed_s v).
    b = 2 * brake * committed_s
    cap = (-b + math.sqrt(b * b + 4 * (bend ** 2 + 2 * brake * view))) / 2
    oracle = traverse(limit, accel)
    viewed = traverse([min(x, cap) for x in limit], accel)
    fixed = traverse([bend] * len(limit), accel)
    return {"view_m": view, "committed_s": committed_s, "brake_mps2": brake, "bend_mps": bend,
            "cap_mps": cap, "oracle_s": oracle, "view_limited_s": viewed, "fixed_s": fixed}


def report(b):
    print("| bound (computed from the run's desired joints, not flown) | value |")
    print("|---|---|")
    print("| the tightest bend's speed at constant speed (the best fixed speed, were the profile "
          "exact) | %.3f m/s |" % b["bend_mps"])
    print("| the view ahead (the image's half height on the plane), committed time, brake | "
          "%.0f mm, %.0f ms, %.2f m/s^2 |" % (b["view_m"] * 1e3, b["committed_s"] * 1e3,
                                            b["brake_mps2"]))
    print("| the view-limited plan's highest speed | %.3f m/s |" % b["cap_mps"])
    print("| traverse: fixed at the bend's speed / view-limited plan / oracle | %.3f / %.3f / "
          "%.3f s |" % (b["fixed_s"], b["view_limited_s"], b["oracle_s"]))
    print("| fixed / view-limited, fixed / oracle | %.3f, %.3f |" % (
        b["fixed_s"] / b["view_limited_s"], b["fixed_s"] / b["oracle_s"]))


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    report(bound(sys.argv[1], sys.argv[2]))


if __name__ == "__main__":
    main()
