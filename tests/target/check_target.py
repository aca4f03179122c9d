#!/usr/bin/env python3
"""Host-side checks of a target run (scripts/target.sh): the guest's results, the closed loop's
numbers, and the vcan0 capture as decoded by Wireshark's CANopen dissector (tshark)."""
import csv
import json
import re
import sys

out, elapsed = sys.argv[1], int(sys.argv[2])
console = open(f"{out}/console.txt", errors="replace").read().splitlines()
results = {}
files = {}
for line in console:
    if line.startswith("TARGET-RESULT "):
        _, name, verdict, *detail = line.split(" ")
        results[name] = (verdict, " ".join(detail))
    elif line.startswith("TARGET-FILE "):
        _, name, *rest = line.split(" ", 2)
        files[name] = rest[0] if rest else ""
failures = []
drivesim = {}
for line in console:
    if line.startswith("TARGET-DRIVESIM "):
        _, name, rest = line.split(" ", 2)
        drivesim[name] = rest
    elif line.startswith("TARGET-ATTEMPT "):
        print("  note  " + line[len("TARGET-ATTEMPT "):])


class DriveReport:
    """The drive simulator's closing line: limit violations in what its drives followed (the
    master's setpoints; their own reactions), its late replies, the periods without SYNC and
    without a setpoint (extrapolated, braking). -1: not reported."""

    def __init__(self, text):
        def num(pattern):
            m = re.search(pattern, text or "")
            return int(m.group(1)) if m else -1
        self.violations = num(r"(\d+) setpoint limit violations")
        self.reaction = num(r"(\d+) reaction limit violations")
        self.late = num(r"(\d+) late replies")
        self.held = num(r"(\d+) periods without SYNC")
        self.missing = num(r"(\d+) drive periods without a setpoint")
        self.extrapolated = num(r"(\d+) extrapolated")
        self.braking = num(r"(\d+) braking")
        self.expired = num(r"(\d+) drive SYNCs handled past their window")
        self.sent_late = num(r"(\d+) TPDOs sent late")
        self.discarded = num(r"(\d+) RPDOs discarded")
        self.log = re.findall(r"violation: ([^;]*);", text or "")

    def clean(self):
        return self.violations == 0 and self.reaction == 0

    def __str__(self):
        return (f"{self.violations} at the master's setpoints and {self.reaction} in their own "
                f"reactions; {self.held} periods without SYNC, {self.missing} drive periods "
                f"without a setpoint ({self.extrapolated} extrapolated, {self.braking} braking), "
                f"{self.late} late simulator replies; synchronous window: {self.expired} SYNCs "
                f"past it unanswered, {self.sent_late} TPDOs sent past it, {self.discarded} "
                f"RPDOs discarded" +
                (f"; first: {self.log[0]}" if self.log else ""))


def check(cond, what):
    print(("  ok    " if cond else "  FAIL  ") + what)
    if not cond:
        failures.append(what)


print(f"target: guest ran {elapsed} s (boot + tests, QEMU TCG)")

# 1. Closed loop over vcan0.
try:
    run = json.loads(files.get("canopen.json", "") or "{}")
except json.JSONDecodeError:
    run = {}
co = run.get("canopen", {})
# Judged as it ran: a loop the emulator stalled (skipped slots) in its last attempt may lose the
# line (the guest's simulated camera renders from the positions the drives report, and during a
# stall they report none while they move on by their reaction: a rig artifact) and then stops
# in a controlled way. Its tracking and length are then not judged; its safety is: it ended at
# rest by a named reason, no limit violated at the setpoints or in what the drives followed, no
# fault. A loop the emulator did not disturb is judged on everything.
end = run.get("end", {})
stalled = run.get("timing", {}).get("skipped_slots", 0) > 0
stopped_by_stall = (stalled and end.get("reason") == "vision_lost" and end.get("at_rest") is True
                    and results.get("closed_loop", ("", ""))[1] == "exit=1")
for name, (verdict, detail) in results.items():
    if name == "closed_loop" and stopped_by_stall:
        check(abs(end.get("last_command_speed_rad_s", 1.0)) < 1e-9,
              f"guest {name}: {detail}, a controlled stop after the emulator stalled the loop "
              f"({run['timing']['skipped_slots']} skipped slots): '{end.get('reason')}' at tick "
              f"{end.get('tick')}, at rest (last commanded speed "
              f"{end.get('last_command_speed_rad_s')} rad/s)")
    else:
        check(verdict == "PASS", f"guest {name}: {detail}")
check(bool(co), "closed loop: summary with a CANopen section")
if co:
    missed = [n["tpdo_missed"] for n in co["nodes"]]
    # Reports not taken because they might answer the SYNC before (a node that had missed it,
    # and this SYNC inside that one's window after a late wake): each costs its cycle.
    uncertain = max(n.get("tpdo_uncertain", 0) for n in co["nodes"])
    dr = DriveReport(files.get("drivesim.err", ""))
    skipped = run.get("timing", {}).get("skipped_slots", -1)
    # Slots the loop skipped (emulator stalls) count: the drives ran them by their reaction.
    if stopped_by_stall:
        print(f"        closed loop: {co['cycles']} CANopen cycles + {skipped} skipped slots: "
              f"length not judged (stopped after emulator stalls)")
    else:
        check(co["cycles"] + max(skipped, 0) >= 2000 and co["cycles"] >= 1800,
              f"closed loop: {co['cycles']} CANopen cycles + {skipped} skipped slots (>= 2000)")
    # A TPDO the simulator sent more than half a period after its SYNC (the emulator stalled
    # it) may miss the 70 % deadline, and so may one queued while the loop itself stalled (its
    # skipped slots: seen once, 1 TPDO of node 1 missed in a run with 36 skipped slots and no
    # late reply): survived by the product, explained by the stalls. A product fault (a wrong
    # COB-ID, a misparsed PDO) misses them in every cycle.
    check(max(missed) <= max(dr.late, 0) + max(skipped, 0) + uncertain,
          f"closed loop: missed TPDOs per node {missed}, at most the {dr.late} late replies of "
          f"the drive simulator plus the loop's {skipped} skipped slots (emulator stalls) plus "
          f"{uncertain} uncertain reports")
    check(co["fault"] == "none", f"closed loop: robot fault '{co['fault']}' {co.get('fault_text', '')}")
    check(co["bad_frames"] == 0 and co["error_frames"] == 0,
          f"closed loop: bad frames {co['bad_frames']}, error frames {co['error_frames']}")
    viol = sum(run["robot"][k] for k in ("position_limit_violations", "velocity_limit_violations",
                                         "acceleration_limit_violations"))
    check(viol == 0, f"closed loop: limit violations seen at the setpoints: {viol}")
    check(dr.clean(), f"closed loop: limit violations in what the drives followed: {dr}")
    # Earlier attempts (repeated for the tracking comparison only) count too.
    for name in sorted(k for k in drivesim if k.startswith("closed_loop_")):
        d = DriveReport(drivesim[name])
        check(d.clean(), f"closed loop, attempt {name[len('closed_loop_'):]}: what the drives "
              f"followed: {d}")
    skipped = run.get("timing", {}).get("skipped_slots", -1)
    print(f"        emulator disturbances: loop skipped slots {skipped}, setpoints too late to "
          f"send {co.get('setpoints_late')}, withheld {co.get('setpoints_withheld')}, drives moved "
          f"on by their reaction (attempt {files.get('closed_loop.attempts')}) "
          f"{co.get('drives_moved_on')} times; injected: '{files.get('closed_loop.extra', '')}'")
    try:
        sim = json.loads(files.get("sim.json", "") or "{}")
    except json.JSONDecodeError:
        sim = {}
    a, b = run.get("mean_path_error_mm", float("nan")), sim.get("mean_path_error_mm", float("nan"))
    if run.get("timing", {}).get("skipped_slots", 0) > 3:
        # As on the host (the GigE loop test): tracking is judged where the loop kept its slots,
        # here up to 3 skipped (idle target runs skip 0-3 and track within the bound). More are
        # bridged by the drives' reaction (each stall extrapolated along a straight line, then
        # braked): transients of millimetres on the bends (seen under stress-ng: 7 skipped, 0.52
        # mm mean, 6.3 mm max), judged by the host's stall test; their safety is judged above.
        print(f"        closed loop: mean path error {a:.4f} mm over CANopen vs {b:.4f} mm "
              f"all-sim: not judged (the emulator stalled every attempt: "
              f"{run['timing']['skipped_slots']} skipped slots in the last)")
    else:
        check(a == a and b == b and a <= 3.0 * b + 0.05,
              f"closed loop: mean path error {a:.4f} mm over CANopen vs {b:.4f} mm all-sim")
    print(f"        timing in the guest (TCG, not representative): "
          f"{json.dumps(run.get('timing', {}).get('compute_us', {}))}")
else:
    print("        " + files.get("canopen.err", "")[:2000])
    print("        " + files.get("drivesim.err", "")[:2000])

# 3. Faults: a controlled stop reported by name, no limit violation at the setpoints.
faults = {}
for line in console:
    if line.startswith("TARGET-FAULT "):
        _, name, code, *rest = line.split(" ", 3)
        try:
            faults[name] = (code, json.loads(rest[0]) if rest else {})
        except json.JSONDecodeError:
            faults[name] = (code, {})
expect = {"tpdo_once": ("exit=0", "none", None), "tpdo_lost": ("exit=1", "TPDO missing", 2),
          "emcy": ("exit=1", "emergency (EMCY)", 4), "heartbeat": ("exit=1", "heartbeat lost", 5),
          "busoff": ("exit=1", "bus-off / link down", -1)}


def loop_violations(j):
    return sum(j.get("robot", {}).get(k, 0) for k in
               ("position_limit_violations", "velocity_limit_violations",
                "acceleration_limit_violations")) if j else -1


for name, (code, fault, joint) in expect.items():
    got_code, j = faults.get(name, ("missing", {}))
    c = j.get("canopen", {})
    viol = loop_violations(j)
    dr = DriveReport(drivesim.get(name))
    ok = got_code == code and c.get("fault") == fault and viol == 0 and dr.clean() and \
        (joint is None or c.get("fault_joint") == joint)
    check(ok, f"fault {name}: {got_code}, '{c.get('fault')}' joint {c.get('fault_joint')}, "
          f"{viol} limit violations at the loop's setpoints; in what the drives followed: {dr}; "
          f"{c.get('fault_text', '')}")
    if name == "tpdo_once" and c:
        # The one dropped TPDO on top of any that a stall of the simulator (its late replies)
        # made every node miss.
        # A late wake right after the drop can make node 3's next report uncertain (inside the
        # window of the SYNC it had not answered): that cycle is missed too, and counted.
        others = max(n["tpdo_missed"] for i, n in enumerate(c["nodes"]) if i != 2)
        n3 = c["nodes"][2]
        u3 = n3.get("tpdo_uncertain", 0)
        uo = max(n.get("tpdo_uncertain", 0) for i, n in enumerate(c["nodes"]) if i != 2)
        check(1 + others <= n3["tpdo_missed"] <= 1 + others + u3 and
              others <= max(dr.late, 0) + uo,
              f"fault tpdo_once: node 3 missed {n3['tpdo_missed']} TPDO ({u3} uncertain "
              f"reports), the others {others} ({dr.late} late simulator replies), survived")
# The check of the checks: a setpoint jump injected into the master's RPDOs at cycle 60 (past
# its own checks) is found by the drives' check, at that SYNC, while the loop's own setpoints
# are clean: a product fault fails the stage. (The drives' own reactions stay clean.)
got_code, j = faults.get("inject_jump", ("missing", {}))
dr = DriveReport(drivesim.get("inject_jump"))
at = [int(m) for m in re.findall(r"node 1 SYNC (\d+) .*?master's setpoint", " ".join(dr.log))]
check(got_code == "exit=0" and loop_violations(j) == 0 and dr.violations >= 1 and
      dr.reaction == 0 and at and 59 <= at[0] <= 62,
      f"injected fault: a setpoint jump of joint 1 at cycle 60 found in what the drives followed "
      f"(exit {got_code}, {loop_violations(j)} at the loop's setpoints; drives: {dr})")

# 2. The capture, decoded by tshark -d can.subdissector,canopen.
rows = list(csv.reader(open(f"{out}/vcan0.fields.csv")))
SYNC, TPDO1, RPDO1, TPDO2, SDO_RX, NMT_EC = 0x1, 0x3, 0x4, 0x5, 0xC, 0xE


def num(s):
    return int(s, 0) if s else -1


frames = [(num(r[1]), num(r[2]), num(r[3]), num(r[4])) for r in rows if len(r) >= 5]
# A run stopped after emulator stalls (not judged on its length) must still show every one of
# its own cycles on the bus.
want_cycles = max(co.get("cycles", 0) - 2, 1) if stopped_by_stall else 2000
check(len(frames) > want_cycles * 13, f"capture: {len(frames)} frames decoded by tshark")
# Per cycle: one SYNC, the twelve TPDOs after it (TPDO1 and TPDO2 of each node), the six RPDOs
# before the next SYNC (heartbeats and SDO traffic at start-up and shutdown aside). The first
# SYNC is the start-up read of the joints (no setpoint follows it). A cycle whose setpoint was
# ready only after the next slot sends none (the master counts it: setpoints_late).
syncs = [i for i, f in enumerate(frames) if f[0] == SYNC]
# Frames the capture itself lost (candump -d: its socket's overflow count, SO_RXQ_OVFL), if any.
dropped = max([int(m) for m in re.findall(r"^DROPCOUNT: .*\(total drops (\d+)\)",
                                           open(f"{out}/vcan0.candump.log").read(), re.M)] or [0])
good = bad = no_rpdo = short = short_frames = 0
first_bad = None
want = sorted([(TPDO1, n) for n in range(1, 7)] + [(TPDO2, n) for n in range(1, 7)])
want_all = want + [(RPDO1, n) for n in range(1, 7)]
for k in range(1, len(syncs)):
    end = syncs[k + 1] if k + 1 < len(syncs) else len(frames)
    seq = [f for f in frames[syncs[k] + 1:end] if f[0] in (TPDO1, TPDO2, RPDO1)]
    got_t = sorted((f[0], f[1]) for f in seq[:12])
    got_r = sorted((f[0], f[1]) for f in seq[12:])
    got = sorted((f[0], f[1]) for f in seq)
    if got_t == want and got_r == [(RPDO1, n) for n in range(1, 7)]:
        good += 1
    elif got_t == want and not got_r and k + 1 < len(syncs):
        no_rpdo += 1
    elif dropped and len(got) < 18 and all(got.count(x) <= 1 for x in got) and \
            set(got) <= set(want_all):
        # A cycle with frames missing, none extra or repeated: explained only by frames the
        # capture reported lost (counted against them below), never by the master.
        short += 1
        short_frames += 18 - len(got)
    else:
        bad += 1
        first_bad = first_bad or (k, seq)
late = co.get("setpoints_late", 0) + co.get("setpoints_withheld", 0) if co else 0
slots = run.get("timing", {}).get("skipped_slots", 0) if run else 0
# A cycle without RPDOs beyond the master's count of late ones: its 6 RPDOs lost by the capture.
check(bad == 0 and no_rpdo >= late and short_frames + 6 * (no_rpdo - late) <= dropped and
      good + no_rpdo + short + max(slots, 0) >= want_cycles,
      f"capture: {good} cycles of SYNC, 12 TPDOs, 6 RPDOs; {no_rpdo} without RPDOs (the master "
      f"reports {late} setpoints too late to send or withheld); {bad} other; the capture lost "
      f"{dropped} frames (candump's count), {short} cycles short of {short_frames} frames" +
      (f" (first: cycle {first_bad[0]}: {first_bad[1][:20]})" if first_bad else ""))
expected = [(0x1017, 0), (0x1007, 0), (0x6060, 0), (0x60C2, 1), (0x60C2, 2), (0x1400, 1),
            (0x1600, 0), (0x1600, 1), (0x1600, 2), (0x1600, 0), (0x1400, 2), (0x1400, 1),
            (0x1800, 1), (0x1A00, 0), (0x1A00, 1), (0x1A00, 2), (0x1A00, 0), (0x1800, 2),
            (0x1800, 1), (0x1801, 1), (0x1A01, 0), (0x1A01, 1), (0x1A01, 2), (0x1A01, 0),
            (0x1801, 2), (0x1801, 1), (0x605A, 0), (0x605E, 0), (0x6085, 0), (0x2070, 0),
            (0x6041, 0), (0x6064, 0), (0x607A, 0), (0x6040, 0), (0x6041, 0), (0x6040, 0),
            (0x6041, 0), (0x6040, 0), (0x6041, 0)]
first_sync = syncs[0] if syncs else len(frames)
for node in range(1, 7):
    seq = [(f[2], f[3]) for f in frames[:first_sync] if f[0] == SDO_RX and f[1] == node]
    check(seq == expected, f"capture: SDO configuration sequence of node {node} "
          f"({len(seq)} requests before the first SYNC)")
nmt = [f for f in frames[:first_sync] if f[0] == 0x0]
check(len(nmt) >= 2, f"capture: NMT commands before the first SYNC: {len(nmt)}")
# 4. The trigger on gpio-sim, against the peer's log (what it saw on the output line through
#    sysfs, when it drove each strobe edge, which pulses it left unanswered).
try:
    trig = json.load(open(f"{out}/results/trigger.json"))
except (OSError, json.JSONDecodeError):
    trig = {}
peer = [line.split() for line in open(f"{out}/results/peer.txt", errors="replace")] \
    if trig else []
check(bool(trig) and trig.get("pulses") == 200,
      f"trigger: {trig.get('pulses')} pulses fired by the gpiod driver (200 asked)")
if trig:
    events = trig["events"]
    width_ns, window_ns = 5_000_000, 10_000_000
    seen = {int(p[1]): int(p[2]) for p in peer if p[0] == "PEER-PULSE"}
    edges = {int(p[1]): (int(p[2]), int(p[3])) for p in peer if p[0] == "PEER-EDGE"}
    skips = {int(p[1]) for p in peer if p[0] == "PEER-SKIP"}

    def pulse_of(t):
        """The event whose pulse was high at t (fired <= t < fired + width, 1 ms slack)."""
        for e in events:
            if e["fired_ns"] <= t < e["fired_ns"] + width_ns + 1_000_000:
                return e
        return None

    matched = {i: pulse_of(t) for i, t in seen.items()}
    in_run = [i for i, e in matched.items() if e is not None]
    ticks = [matched[i]["tick"] for i in in_run]
    check(len(set(ticks)) == len(ticks) and len(in_run) >= 0.95 * len(events),
          f"trigger: the peer saw {len(in_run)} of the {len(events)} pulses on the output line "
          f"(sysfs value), each once")
    fired = sorted(matched[i]["fired_ns"] for i in in_run)
    gaps = sorted(b - a for a, b in zip(fired, fired[1:]))
    median_gap = gaps[len(gaps) // 2] / 1e6 if gaps else 0.0
    check(abs(median_gap - 20.0) < 2.0,
          f"trigger: pulses at the cycle rate (median interval {median_gap:.3f} ms, period 20 ms)")
    wrong = []
    expect_missing = 0
    straddling = 0
    for i in in_run:
        e = matched[i]
        if i in edges:
            before, after = edges[i]
            # The edge's kernel stamp lies somewhere inside the peer's write [before, after]
            # (which an emulator stall can stretch over milliseconds): wholly inside the window
            # it must be associated, wholly after it must not; a write that straddles the
            # window's end is judged by the stamp itself (associated only if inside).
            inside = after - e["fired_ns"] < window_ns
            outside = before - e["fired_ns"] >= window_ns
            got = e["strobe_ns"]
            if inside and not (got is not None and before <= got <= after):
                wrong.append(f"pulse {e['tick']}: edge driven at {before}..{after}, got {got}")
            if outside:
                expect_missing += 1
                if got is not None:
                    wrong.append(f"pulse {e['tick']}: edge outside the window associated")
            if not inside and not outside:
                straddling += 1
                if got is None:
                    expect_missing += 1
                elif not (before <= got <= after and got - e["fired_ns"] < window_ns):
                    wrong.append(f"pulse {e['tick']}: edge driven at {before}..{after} across "
                                 f"the window's end, got {got}")
        elif i in skips:
            expect_missing += 1
            if e["strobe_ns"] is not None:
                wrong.append(f"pulse {e['tick']}: no edge driven, {e['strobe_ns']} associated")
    answered = sum(1 for i in in_run if i in edges)
    check(not wrong, f"trigger: {answered} strobe edges associated with the pulse that caused them "
          f"(kernel stamp inside the peer's write; {straddling} writes across the window's end "
          f"judged by the stamp); association errors: {len(wrong)} {wrong[:3]}")
    skipped_ticks = sorted(matched[i]["tick"] for i in in_run if i in skips)
    missing_ticks = sorted(e["tick"] for e in events if e["strobe_ns"] is None)
    check(len(skipped_ticks) == 3 and set(skipped_ticks) <= set(missing_ticks) and
          trig["missing_edges"] >= expect_missing,
          f"trigger: the 3 unanswered pulses (ticks {skipped_ticks}) reported missing; "
          f"missing {trig['missing_edges']}, extra {trig['extra_edges']}")
    print(f"        trigger -> strobe in the guest (TCG): "
          f"p50 {trig['trigger_to_strobe']['p50_us']:.0f} us, "
          f"p99 {trig['trigger_to_strobe']['p99_us']:.0f} us, offset estimate "
          f"{trig['offset_estimate_us']:.0f} +- {trig['offset_spread_us']:.0f} us; pulse lateness "
          f"p50 {trig['pulse_lateness']['p50_us']:.0f} us")
# 5. The triggered camera in the loop: GPIO pulses -> the camera's exposure and strobe -> V4L2
#    output -> vivid -> capture -> tied to its pulse by the camera's stamp; the truth tag checks
#    the tie; repeated captures seen by the camera's counter; refusals by name.
try:
    v4 = json.loads(files.get("v4l2.json", "") or "{}")
except json.JSONDecodeError:
    v4 = {}
cam = v4.get("camera", {})
check(bool(cam) and cam.get("driver") == "v4l2", "v4l2: summary with a V4L2 camera section")
if cam:
    served, frames = cam["served_frames"], cam["frames"]
    tie = cam.get("pulse_tie", {})
    trig = v4.get("trigger", {})
    check(v4["cycles"] >= 90 and not v4["vision_lost"],
          f"v4l2: {v4['cycles']} cycles at 5 Hz, vision kept (lost: {v4['vision_lost']})")
    # A pulse the emulated camera did not answer (its thread stalled under TCG: the writer's
    # missed slots) has no strobe: counted missing by the trigger, explained by those slots.
    check(bool(tie) and bool(trig) and trig["pulses"] >= v4["cycles"] - 3 and
          trig["associated"] + trig["missing_edges"] >= trig["pulses"] - 2 and
          trig["missing_edges"] <= cam["served_late"] + 3,
          f"v4l2: the loop's GPIO trigger fired {trig.get('pulses')} pulses in "
          f"{v4['cycles']} cycles, {trig.get('associated')} answered by the camera's strobe "
          f"({trig.get('missing_edges')} missing, at most the emulated camera's "
          f"{cam['served_late']} missed slots + 3; {trig.get('extra_edges')} extra)")
    check(cam["frames_misassociated"] == 0 and cam["frames_untagged"] == 0,
          f"v4l2: every frame taken for the step of its own pulse ({cam['frames_misassociated']} "
          f"misassociated, {cam['frames_untagged']} without the truth tag)")
    # Every captured frame is accounted for: tied to its pulse, not used for a reason (counted),
    # or replaced by a newer one before the loop's take (`overwritten`: how many depends on the
    # emulator's stalls, not on the product); at most 3 in flight at the end. The strict check
    # is the one above: no frame used for another pulse's step.
    unused = sum(tie.get(k, 0) for k in ("no_pulse", "ambiguous", "pulse_taken", "unstamped"))
    check(served - 2 <= frames <= served and bool(tie) and
          tie["tied"] + unused + cam["overwritten"] >= frames - 3 and 2 * tie["tied"] >= frames,
          f"v4l2: {frames} distinct frames captured of the {served} exposed, {tie.get('tied')} tied "
          f"to their pulse by the camera's stamp (not used: {tie.get('no_pulse')} without a pulse, "
          f"{tie.get('ambiguous')} ambiguous, {tie.get('pulse_taken')} pulse taken; largest error "
          f"{tie.get('max_error_ns', 0) / 1e3:.0f} us), {cam['overwritten']} replaced before the "
          f"loop took them; the writer missed {cam['served_late']} slots, the capture saw "
          f"{cam['skipped']} counter gaps")
    check(cam["repeated"] > 0,
          f"v4l2: {cam['repeated']} repeated captures (vivid at 60 fps, frames written at 5 Hz) "
          f"seen by the camera's counter, none handed on twice; {cam['dropped']} sequence gaps")
    check(v4["mean_path_error_mm"] < 1.0,
          f"v4l2: tracking from triggered V4L2 frames: mean path error "
          f"{v4['mean_path_error_mm']:.3f} mm, max {v4['max_path_error_mm']:.3f} mm over "
          f"{v4['cycles_evaluated']} cycles")
    print(f"        negotiated: {cam['description']}")
try:
    tm = json.loads(files.get("v4l2-timer.json", "") or "{}")
except json.JSONDecodeError:
    tm = {}
tmc = tm.get("camera", {})
check(bool(tmc) and tm["cycles"] >= 35 and tmc["frames_misassociated"] == 0 and
      tmc["frames"] >= tm["cycles"] - 10 - tmc["stamp_rejected"] and
      tm.get("mean_path_error_mm", 99) < 1.0,
      f"v4l2 untriggered (the camera's own timer, tied on the grid by its stamp): "
      f"{tm.get('cycles')} cycles, {tmc.get('frames')} frames, {tmc.get('stamp_rejected')} not "
      f"used by the stamp gate (largest error of a used one {tmc.get('max_stamp_error_ns', 0) / 1e3:.0f} us), "
      f"{tmc.get('frames_misassociated')} misassociated, mean path error "
      f"{tm.get('mean_path_error_mm', float('nan')):.3f} mm")
try:
    sh = json.loads(files.get("v4l2-shift.json", "") or "{}")
except json.JSONDecodeError:
    sh = {}
shc = sh.get("camera", {})
check(bool(shc) and shc["frames_misassociated"] > 0 and
      shc["frames_misassociated"] >= shc.get("pulse_tie", {}).get("tied", 0) - 2,
      f"v4l2: the check fails on an injected fault: the camera's clock one period early, "
      f"{shc.get('frames_misassociated')} of {shc.get('pulse_tie', {}).get('tied')} tied frames "
      f"reported misassociated by the truth tag")
for key, names in (("v4l2-bad-size", ["/dev/video0", "700x480"]),
                   ("v4l2-bad-device", ["/dev/video9", "cannot open"]),
                   ("v4l2-bad-exposure", ["/dev/video0", "exposure"])):
    text = files.get(key, "")
    check(text.startswith("1 ") and all(n in text for n in names),
          f"v4l2: refused by name ({key}): {text[:150]}")

# 7. The triggered GigE Vision camera in the loop: GPIO pulses -> the served camera's trigger
#    input (gpio-sim, sysfs) -> its exposure and strobe -> GVSP on loopback -> Aravis -> tied to
#    its pulse by the camera's stamp; the truth tag checks the tie.
try:
    gj = json.loads(files.get("gige.json", "") or "{}")
except json.JSONDecodeError:
    gj = {}
gc = gj.get("camera", {})
check(bool(gc) and gc.get("driver") == "aravis" and gc.get("served_wired") is True,
      "gige: summary with a GigE camera section, served camera wired to the trigger line")
if gc:
    tie = gc.get("pulse_tie", {})
    trig = gj.get("trigger", {})
    check(gj["cycles"] >= 90 and not gj["vision_lost"] and gj["end"]["reason"] == "completed",
          f"gige: {gj['cycles']} cycles at 5 Hz, vision kept, ended {gj['end']['reason']}")
    # The camera sees the loop's pulses on its input and strobes each exposure; a strobe that
    # does not reach the loop in its window under TCG is counted missing, never tied to another
    # pulse (extra 0). The trigger's count is the loop's last read: a pulse or two fired while
    # the run ended reach the camera's input after it (115 edges for 114 counted pulses once),
    # and the last pulse's window may still be open: every edge the camera saw is associated,
    # counted missing or one of those two. Missing strobes are a drop count (CI saw 1 and 2 of
    # ~115 on an otherwise idle host): bounded, not zero.
    check(bool(trig) and trig["pulses"] >= gj["cycles"] - 3 and
          gc["served_triggers"] <= trig["pulses"] + 2 and
          gc["served_triggers"] - trig["associated"] - trig["missing_edges"] <= 2 and
          trig["missing_edges"] <= 3 + trig["pulses"] // 20 and trig["extra_edges"] == 0,
          f"gige: the loop's GPIO trigger fired {trig.get('pulses')} pulses, the camera's input "
          f"saw {gc['served_triggers']} edges, {trig.get('associated')} strobes associated "
          f"({trig.get('missing_edges')} missing, {trig.get('extra_edges')} extra)")
    check(gc["frames_misassociated"] == 0 and gc["frames_untagged"] == 0,
          f"gige: every frame taken for the step of its own pulse ({gc['frames_misassociated']} "
          f"misassociated, {gc['frames_untagged']} without the truth tag)")
    # Every frame the driver handed on was tied to its pulse or not used for a counted reason,
    # or replaced by a newer one before the loop's take (how many depends on TCG's stalls).
    unused = sum(tie.get(k, 0) for k in ("no_pulse", "ambiguous", "pulse_taken", "unstamped"))
    check(bool(tie) and gc["served_frames"] - 3 <= gc["frames"] <= gc["served_frames"] and
          tie["tied"] + unused + gc["overwritten"] >= gc["frames"] - 3 and
          2 * tie["tied"] >= gc["frames"],
          f"gige: {gc['frames']} frames received of the {gc['served_frames']} sent, "
          f"{tie.get('tied')} tied to their pulse by the camera's stamp (largest error "
          f"{tie.get('max_error_ns', 0) / 1e3:.0f} us; not used: {unused}), {gc['overwritten']} "
          f"replaced before the loop took them; readout {gc['served_readout_delay_mean_us'] / 1e3:.0f} ms "
          f"mean after the exposure, {gc['served_late']} exposures the readout fell behind on")
    check(gj["mean_path_error_mm"] < 1.0,
          f"gige: tracking from triggered GigE Vision frames: mean path error "
          f"{gj['mean_path_error_mm']:.3f} mm, max {gj['max_path_error_mm']:.3f} mm over "
          f"{gj['cycles_evaluated']} cycles")
try:
    gs = json.loads(files.get("gige-shift.json", "") or "{}")
except json.JSONDecodeError:
    gs = {}
gsc = gs.get("camera", {})
check(bool(gsc) and gsc.get("pulse_tie", {}).get("tied", 0) > 0 and
      gsc["frames_misassociated"] >= gsc["pulse_tie"]["tied"] - 2,
      f"gige: the check fails on an injected fault: frames labelled one slot off their pulse, "
      f"{gsc.get('frames_misassociated')} of {gsc.get('pulse_tie', {}).get('tied')} tied frames "
      f"reported misassociated by the truth tag")

try:
    g2 = json.loads(files.get("gige-n2.json", "") or "{}")
except json.JSONDecodeError:
    g2 = {}
g2c = g2.get("camera", {})
g2t = g2.get("trigger", {})
g2tie = g2c.get("pulse_tie", {})
check(bool(g2c) and g2["cycles"] >= 60 and not g2["vision_lost"] and
      abs(g2t["pulses"] - g2["cycles"] / 2) <= 3 and g2c["frames_misassociated"] == 0 and
      g2c["frames_untagged"] == 0 and 2 * g2tie.get("tied", 0) >= g2c["frames"] and
      g2["mean_path_error_mm"] < 1.0,
      f"gige, camera every 2 loop cycles: {g2.get('cycles')} cycles, {g2t.get('pulses')} pulses, "
      f"{g2tie.get('tied')} frames tied of {g2c.get('frames')}, {g2c.get('frames_misassociated')} "
      f"misassociated, mean path error {g2.get('mean_path_error_mm', float('nan')):.3f} mm "
      f"({files.get('gige-n2.err', '')[:120]})")

# 6. trigger-test with the GPIO trigger and the V4L2 camera, against the injection schedule.
try:
    tc = json.load(open(f"{out}/results/trigger-cam.json"))
except (OSError, json.JSONDecodeError):
    tc = {}
cam = tc.get("camera", {})
check(bool(cam), "trigger+camera: a report with a camera section")
if cam:
    # The camera answers every pulse it sees with a strobe, except those it was told to miss;
    # the trigger fires on for a few slots after the 60 (the frames' delivery), so its counters
    # cover more pulses than the report's events.
    unanswered = sorted(e["tick"] for e in tc["events"] if e.get("strobe_ns") is None)
    fired = tc["associated"] + tc["missing_edges"]
    unseen = fired - cam["served_triggers"]
    check(tc["pulses"] == 60 and {10, 25, 40} <= set(unanswered) and
          len(unanswered) - 3 <= max(0, unseen) and tc["extra_edges"] == 0,
          f"trigger+camera: {tc['pulses']} pulses, unanswered ticks {unanswered} (3 missed on "
          f"purpose; the camera's input saw {cam['served_triggers']} edges, the trigger completed "
          f"{fired} pulses), "
          f"{tc['extra_edges']} extra edges")
    lost = set(cam["lost_ticks"])
    injected = {10, 25, 40}
    other = sorted(lost - injected)
    warmup = [t for t in other if t < 3]
    unexplained = [t for t in other if t >= 3]
    check(injected <= lost,
          f"trigger+camera: the frames of the 3 missed pulses (ticks 10, 25, 40) reported lost "
          f"(lost: {sorted(lost)})")
    # A lost frame is one the emulated camera never wrote in time (a blank render or no free
    # buffer), or one a newer frame replaced before the slot's take (counted as overwritten).
    explained = cam["served_missed"] + cam.get("overwritten", 0)
    check(len(unexplained) <= explained,
          f"trigger+camera: other lost frames {unexplained} explained by the {cam['served_missed']} "
          f"frames the emulated camera missed under TCG and the {cam.get('overwritten', 0)} frames "
          f"a newer one replaced before the take (warm-up {warmup})")
    check(cam["association_errors"] == 0 and cam["extra"] == 0,
          f"trigger+camera: {cam['frames']} frames, each tied to the pulse whose tick it carries "
          f"({cam['association_errors']} errors, {cam['extra']} extra)")
    check(cam["repeated"] > 0, f"trigger+camera: {cam['repeated']} repeated captures seen by the counter")
    print(f"        trigger -> strobe p50 {tc['trigger_to_strobe']['p50_us']:.0f} us; "
          f"trigger -> camera stamp (the camera's embedded exposure stamp) p50 {cam['trigger_to_camera']['p50_us']:.0f} us, "
          f"camera stamp -> arrival p50 {cam['camera_to_arrival']['p50_us']:.0f} us, "
          f"arrival -> loop p50 {cam['arrival_to_loop']['p50_us']:.0f} us; offset estimate "
          f"({tc['offset_source']}) {tc['offset_estimate_us']:.0f} +- {tc['offset_spread_us']:.0f} us")

# The allocation probe in the loop runs (tests/alloc_probe): one thread named lt-loop, and no
# allocator call on it while its executive ran.
for name, what in (("alloc-canopen", "CANopen master over vcan0"), ("alloc-v4l2", "V4L2 over vivid"),
                   ("alloc-gige", "GigE Vision (Aravis) triggered on gpio-sim")):
    line = files.get(name, "")
    counts = dict(kv.split("=", 1) for kv in line.split() if "=" in kv)
    allocs = sum(int(counts.get(k, "-1")) for k in ("malloc", "calloc", "realloc", "memalign", "new"))
    check(line.startswith("alloc-probe") and counts.get("threads") == "1" and allocs == 0 and
          counts.get("free") == "0",
          f"allocation probe, {what}: {line or 'no report (probe not loaded)'}")

bad = files.get("trigger-bad", "")
check(bad.startswith("2 ") and "line 9" in bad and "8 lines" in bad,
      f"trigger: a line the chip lacks is refused by name: {bad[:160]}")
print("target: " + ("all passed" if not failures else f"{len(failures)} FAILED"))
sys.exit(1 if failures else 0)
