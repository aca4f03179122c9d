#!/usr/bin/env python3
"""Judges a run of the emulated cabinet PC (scripts/cabinet.sh).

Usage: check_deploy.py OUTDIR

Reads OUTDIR/results.txt (the guest's second serial port, tests/deploy/guest-deploy.sh's marker
lines), unpacks the whole files it sent into OUTDIR/guest/, adds the checks decided here (the
doctor's JSON, the file-system listing before and after install + purge), prints a summary table
and exits 1 naming every failed check, or a check that never reported (the guest stopped early).
"""
import base64
import gzip
import json
import os
import re
import sys

# Every check the guest must report (a missing one fails: the guest did not get there).
GUEST_CHECKS = [
    "boot", "kernel_rt", "listing_before",
    "dpkg_install", "dpkg_status", "user", "group", "user_groups", "state_dir", "man_page",
    "units_verify", "not_started", "udev_rule",
    "doctor_root_ran", "doctor_user_ran", "doctor_unit_ran",
    "sim_start", "sim_uid", "sim_loop_fifo", "sim_vmlck", "sim_caps", "sim_loop_caps",
    "sim_nonewprivs", "sim_running", "sim_stop", "sim_summary",
    "vcan0", "can_raw_unprivileged", "drivesim_start", "drivesim_uid", "drivesim_caps",
    "drivesim_nonewprivs", "drivesim_fifo", "vcan_start", "vcan_uid", "vcan_loop_fifo", "vcan_vmlck", "vcan_caps",
    "vcan_loop_caps", "vcan_nonewprivs", "vcan_running", "vcan_stop", "drivesim_stop",
    "vcan_progress", "vcan_drives_clean",
    "devices_present", "devices_groups",
    "watchdog", "watchdog_drives",
    "dpkg_purge", "prerm_stops_running", "purge_dpkg_status", "purge_user", "purge_group", "purge_dirs", "purge_units",
]

# What may differ in the file system after install and purge, and why. Keys are regular
# expressions on the path; a changed path matching none fails the check.
LISTING_ALLOWED = [
    (r"^/etc/(passwd|group|shadow|gshadow)-$",
     "the backup adduser/deluser keep of the file they edit (the file itself is back as it was)"),
    (r"^/var/log/dpkg\.log$", "dpkg's log of the install and the purge"),
    (r"^/var/log/alternatives\.log$", "dpkg's alternatives log"),
]


def parse(path):
    results, files, times, blobs, order = {}, {}, {}, {}, []
    done = None
    blob_name, blob_lines = None, []
    with open(path, errors="replace") as f:
        for raw in f:
            line = raw.rstrip("\r\n")
            if blob_name is not None:
                if line == "DEPLOY-BLOB-END " + blob_name:
                    try:
                        blobs[blob_name] = gzip.decompress(base64.b64decode("".join(blob_lines)))
                    except Exception as e:  # a damaged transfer
                        blobs[blob_name] = ("(undecodable: %s)" % e).encode()
                    blob_name, blob_lines = None, []
                else:
                    blob_lines.append(line.strip())
                continue
            parts = line.split(" ", 3)
            tag = parts[0]
            if tag == "DEPLOY-RESULT" and len(parts) >= 3:
                results[parts[1]] = (parts[2], parts[3] if len(parts) > 3 else "")
                order.append(parts[1])
            elif tag == "DEPLOY-FILE" and len(parts) >= 2:
                files[parts[1]] = line.split(" ", 2)[2] if len(line.split(" ", 2)) > 2 else ""
            elif tag == "DEPLOY-TIME" and len(parts) >= 3:
                times[parts[1]] = parts[2]
            elif tag == "DEPLOY-BLOB-BEGIN" and len(parts) >= 2:
                blob_name, blob_lines = parts[1], []
            elif tag == "DEPLOY-DONE":
                done = parts[1] if len(parts) > 1 else "?"
    return results, files, times, blobs, order, done


def doctor_checks(files):
    """The doctor's JSON: the kernel must be PREEMPT_RT for every caller; with the unit's rights
    (systemd-run with its User, capabilities and limits) the limits must pass."""
    out = {}
    levels = {}
    for who in ("root", "user", "unit"):
        name = "doctor.%s.json" % who
        try:
            j = json.loads(files.get(name, ""))
            lv = {c["name"]: c["level"] for c in j["checks"]}
        except Exception as e:
            out["doctor_%s_json" % who] = ("FAIL", "%s is no doctor JSON: %s" % (name, e))
            continue
        levels[who] = lv
        rt = lv.get("kernel.preempt_rt")
        out["doctor_%s_preempt_rt" % who] = ("PASS" if rt == "PASS" else "FAIL",
                                            "kernel.preempt_rt %s (exit %s)" %
                                            (rt, files.get("doctor.%s.exit" % who, "?")))
    if "unit" in levels:
        lv = levels["unit"]
        ok = lv.get("limits.rtprio") == "PASS" and lv.get("limits.memlock") == "PASS"
        out["doctor_unit_limits"] = ("PASS" if ok else "FAIL",
                                     "with the unit's rights: limits.rtprio %s, limits.memlock %s"
                                     % (lv.get("limits.rtprio"), lv.get("limits.memlock")))
    # The V4L2 camera and the GPIO trigger opened by doctor as the loop opens them: with the
    # unit's rights both must pass; as a user in neither group (DynamicUser) both must fail.
    def device(name, check):
        try:
            c = {x["name"]: x for x in json.loads(files.get(name, ""))["checks"]}
        except Exception as e:
            return "none", "%s is no doctor JSON: %s" % (name, e)
        x = c.get(check, {})
        return x.get("level", "none"), x.get("detail", "not reported")
    for check, key in (("device.v4l2", "devices_v4l2_unit"), ("device.gpio", "devices_gpio_unit")):
        lvl, detail = device("doctor.devices.json", check)
        out[key] = ("PASS" if lvl == "PASS" else "FAIL", "%s %s: %s" % (check, lvl, detail))
    bad = [device("doctor.nogroups.json", c) for c in ("device.v4l2", "device.gpio")]
    ok = all(lvl == "FAIL" and "not readable and writable" in d for lvl, d in bad)
    out["devices_refused_without_groups"] = (
        "PASS" if ok else "FAIL",
        "a user in neither group: device.v4l2 %s (%s); device.gpio %s (%s)" %
        (bad[0][0], bad[0][1], bad[1][0], bad[1][1]))
    # The vcan bus: a virtual one, no bit rate (netlink says what kind of link it is).
    lvl, detail = device("doctor.vcan.json", "device.can")
    out["doctor_vcan_bus"] = ("PASS" if lvl == "PASS" and "virtual bus" in detail else "FAIL",
                              "device.can %s: %s" % (lvl, detail))
    return out, levels


def listing_check(blobs):
    diff = blobs.get("listing.diff")
    if diff is None:
        return ("FAIL", "no listing diff from the guest"), [], []
    changed = {}
    for line in diff.decode(errors="replace").splitlines():
        if not line[:2] in ("< ", "> "):
            continue
        fields = line[2:].split("\t")
        path = fields[-1] if fields[0] == "md5" else fields[0]
        if fields[0] == "md5":
            path = fields[1].split("  ", 1)[-1]
        changed.setdefault(path, []).append(line)
    justified, unjustified = [], []
    for path in sorted(changed):
        why = next((w for rx, w in LISTING_ALLOWED if re.search(rx, path)), None)
        (justified if why else unjustified).append((path, why, changed[path]))
    if unjustified:
        return (("FAIL", "after purge the file system differs from before install at: " +
                 "; ".join("%s (%s)" % (p, " | ".join(l)) for p, _, l in unjustified)),
                justified, unjustified)
    return (("PASS", "%d paths differ, each justified: %s" %
             (len(justified), ", ".join(p for p, _, _ in justified)) if justified else
             "identical"), justified, unjustified)


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    outdir = sys.argv[1]
    path = os.path.join(outdir, "results.txt")
    if not os.path.exists(path):
        path = os.path.join(outdir, "results.log")
    if not os.path.exists(path):
        print("check_deploy: no results from the guest (%s): it did not boot to the test unit; "
              "see %s" % (path, os.path.join(outdir, "console.txt")))
        return 1
    results, files, times, blobs, order, done = parse(path)
    gdir = os.path.join(outdir, "guest")
    os.makedirs(gdir, exist_ok=True)
    for name, data in blobs.items():
        with open(os.path.join(gdir, name), "wb") as f:
            f.write(data)
    for name, value in files.items():
        with open(os.path.join(gdir, name + ".line"), "w") as f:
            f.write(value + "\n")

    checks = {}  # name -> (status, detail, origin)
    for n in order:
        checks[n] = results[n] + ("guest",)
    for n in GUEST_CHECKS:
        if n not in checks:
            checks[n] = ("FAIL", "never reported: the guest did not get there", "guest")
    dc, levels = doctor_checks(files)
    for n, v in dc.items():
        checks[n] = v + ("host",)
    lc, justified, _ = listing_check(blobs)
    checks["listing_after_purge"] = lc + ("host",)
    checks["guest_done"] = (("PASS", "guest script ran to its end in %s s" % done) if done else
                            ("FAIL", "no DEPLOY-DONE: the guest script ended early or the boot "
                             "hit its time limit")) + ("host",)

    # The summary table.
    host_t = {}
    ht = os.path.join(outdir, "host-timing.txt")
    if os.path.exists(ht):
        for line in open(ht):
            k, _, v = line.strip().partition(" ")
            host_t[k] = v
    print("== cabinet deploy checks (%s)" % outdir)
    w = max(len(n) for n in checks)
    for n, (s, d, o) in checks.items():
        d = d if len(d) <= 150 else d[:147] + "..."
        print("%-4s  %-*s  %s" % (s, w, n, d))
    if levels:
        print("== doctor findings (data: FAIL/WARN under TCG are expected)")
        names = []
        for lv in levels.values():
            names += [k for k in lv if k not in names]
        print("  %-22s %-6s %-6s %-6s" % ("check", "root", "user", "unit"))
        for k in names:
            print("  %-22s %-6s %-6s %-6s" % (k, *(levels.get(w_, {}).get(k, "-")
                                                  for w_ in ("root", "user", "unit"))))
    if justified:
        print("== file system after purge vs. before install: justified differences")
        for p, why, _ in justified:
            print("  %s: %s" % (p, why))
    for k in ("drivesim.report", "drivesim.after_watchdog"):
        if k in files:
            print("== %s: %s" % (k, files[k][:400]))
    print("== times (s)")
    print("  " + ", ".join("%s %s" % kv for kv in times.items()))
    if host_t:
        print("  host: " + ", ".join("%s %s" % kv for kv in host_t.items()))
    failed = [(n, d) for n, (s, d, _) in checks.items() if s != "PASS"]
    npass = len(checks) - len(failed)
    print("cabinet: %d passed, %d failed" % (npass, len(failed)))
    if failed:
        for n, d in failed:
            print("FAILED %s: %s" % (n, d))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
