#!/bin/sh
# linetrack doctor against a GigE Vision camera on its interface: Aravis' fake camera as its own
# process on 127.0.0.1, doctor asks it on lo (unicast GVCP, no discovery) and must PASS, asks an
# address where no camera is and must FAIL. Runs inside a private network namespace with loopback
# alone (ctest starts it under `unshare -n`); refuses to run where any other interface exists.
set -eu
linetrack=$1
cfg=$2
# (ip's view is this namespace's; /sys/class/net may still show the host's.)
for i in $(ip -o link show | awk -F': ' '{print $2}'); do
  [ "$i" = lo ] || { echo "doctor_gige: interface $i present: run inside unshare -n" >&2; exit 1; }
done
ip link set lo up
arv-fake-gv-camera-0.8 -i 127.0.0.1 >/dev/null 2>&1 &
fake=$!
trap 'kill $fake 2>/dev/null || true' EXIT
sleep 1
gige="--set camera.driver=aravis --set camera.aravis.interface=lo --probe 0 --json"
# shellcheck disable=SC2086
"$linetrack" doctor -c "$cfg" $gige --set camera.aravis.device=127.0.0.1 >/tmp/doctor-gige-$$.json || true
# shellcheck disable=SC2086
"$linetrack" doctor -c "$cfg" $gige --set camera.aravis.device=127.0.0.9 >/tmp/doctor-nogige-$$.json || true
python3 - /tmp/doctor-gige-$$.json /tmp/doctor-nogige-$$.json <<'PY'
import json, sys
def gige(path):
    checks = json.load(open(path))["checks"]
    return next(c for c in checks if c["name"] == "device.gige")
good, bad = gige(sys.argv[1]), gige(sys.argv[2])
print("camera there:", good["level"], good["detail"])
print("no camera:   ", bad["level"], bad["detail"])
ok = good["level"] == "PASS" and "no discovery" in good["detail"] and bad["level"] == "FAIL"
sys.exit(0 if ok else 1)
PY
rc=$?
rm -f /tmp/doctor-gige-$$.json /tmp/doctor-nogige-$$.json
exit $rc
