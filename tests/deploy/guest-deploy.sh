#!/bin/bash
# Runs inside the emulated cabinet PC (scripts/cabinet.sh) as cabinet-deploy.service, root, with
# systemd as PID 1: installs the project's packages with dpkg and exercises the service. Prints on
# the second serial port (/dev/ttyS1, the host's results.log), one line each:
#   DEPLOY-RESULT <name> PASS|FAIL <detail>     a check decided here
#   DEPLOY-FILE <name> <one-line content>       raw data (the host checks some of it itself)
#   DEPLOY-TIME <step> <seconds>
#   DEPLOY-BLOB-BEGIN <name> / base64 of gzip / DEPLOY-BLOB-END <name>   a whole file
#   DEPLOY-DONE <total seconds>
# The host (tests/deploy/check_deploy.py) decides; a check missing from the output fails there.
# Faults on purpose: /opt/cabinet/inject (LINETRACK_CABINET_INJECT, see scripts/cabinet.sh).
set -u
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LC_ALL=C
exec 3>/dev/ttyS1
w=/run/cabinet
mkdir -p $w
cd /
inject=$(cat /opt/cabinet/inject 2>/dev/null)
injected() { case ",$inject," in *",$1,"*) return 0 ;; esac; return 1; }

say() { printf '%s\n' "$*" >&3; printf '%s\n' "$*"; }
result() {  # name PASS|FAIL detail...
  local n=$1 s=$2
  shift 2
  say "DEPLOY-RESULT $n $s $*"
}
verdict() { [ "$1" = 0 ] && echo PASS || echo FAIL; }  # exit status -> PASS|FAIL
oneline() { tr '\n\r\t' '   ' | cut -c1-6000; }
dfile() { say "DEPLOY-FILE $1 $(oneline <"$2")"; }         # name file
dval() { say "DEPLOY-FILE $1 $(printf '%s' "$2" | oneline)"; }  # name value
blob() {  # name file: the whole file, compressed (serial only, not the journal)
  printf 'DEPLOY-BLOB-BEGIN %s\n' "$1" >&3
  gzip -9c <"$2" | base64 -w 120 >&3
  printf 'DEPLOY-BLOB-END %s\n' "$1" >&3
}
now() { date +%s.%N; }
T0=$(now)
step_t=$T0
step_name=
step() {  # the next step's name; prints the time of the previous one
  local t
  t=$(now)
  [ -n "$step_name" ] && say "DEPLOY-TIME $step_name $(awk "BEGIN {printf \"%.1f\", $t - $step_t}")"
  step_name=$1
  step_t=$t
  say "DEPLOY-STEP $1"
}
secs_since() { awk "BEGIN {printf \"%.2f\", $(now) - $1}"; }
# Wait until a command succeeds: seconds, command...
wait_for() {
  local end
  end=$(awk "BEGIN {printf \"%.3f\", $(now) + $1}")
  shift
  while ! "$@" >/dev/null 2>&1; do
    awk "BEGIN {exit !($(now) > $end)}" && return 1
    sleep 0.2
  done
  return 0
}
prop() { systemctl show -p "$2" --value "$1"; }   # unit property
# The journal of one run of a unit (its invocation: the service's output and systemd's lines
# about it), not of the unit's earlier runs.
journal() { journalctl --no-pager -o cat _SYSTEMD_INVOCATION_ID="$1" + INVOCATION_ID="$1"; }
journal_has() { journal "$1" | grep -qF -- "$2"; }
unit_ended() { case "$(prop "$1" ActiveState)" in failed | inactive) return 0 ;; esac; return 1; }

# ---- 0. boot ------------------------------------------------------------------------------------
step boot_info
booted=$(cut -d' ' -f1 /proc/uptime)
state=$(systemctl is-system-running --wait 2>/dev/null)
ready=$(cut -d' ' -f1 /proc/uptime)
say "DEPLOY-TIME kernel_to_test_unit $booted"
say "DEPLOY-TIME kernel_to_boot_finished $ready"
dval systemd-analyze.time "$(systemd-analyze time 2>&1)"
systemd-analyze blame --no-pager 2>/dev/null | head -15 >$w/blame.txt
dfile systemd-analyze.blame $w/blame.txt
failed=$(systemctl --failed --plain --no-legend 2>/dev/null | awk '{print $1}' | tr '\n' ' ')
result boot "$([ "$state" = running ] && echo PASS || echo FAIL)" \
  "system $state after $ready s (kernel start to boot finished); failed units: ${failed:-none}; pid1 $(cat /proc/1/comm)"
rt=$(cat /sys/kernel/realtime 2>/dev/null)
result kernel_rt "$([ "$rt" = 1 ] && echo PASS || echo FAIL)" "/sys/kernel/realtime=$rt $(uname -r)"
dval os-release "$(grep -E '^(PRETTY_NAME|VERSION_ID)=' /etc/os-release)"
dval systemd-version "$(systemctl --version | head -1)"

# ---- a. the file system before installing ------------------------------------------------------
# Path, type, mode, owner, size (files) or target (links); the contents of every file in /etc.
listing() {
  find / \( -path /proc -o -path /sys -o -path /dev -o -path /run -o -path /tmp -o -path /var/tmp \
    -o -path /var/log/journal -o -path /var/cache -o -path /var/lib/dpkg -o -path /var/lib/apt \
    -o -path /var/lib/systemd \) -prune -o \
    \( -type f -printf '%p\t%y\t%m\t%u:%g\t%s\n' -o -type l -printf '%p\t%y\t-\t%u:%g\t%l\n' \
    -o -printf '%p\t%y\t%m\t%u:%g\n' \) | LC_ALL=C sort
  find /etc -type f -print0 | LC_ALL=C sort -z | xargs -0 md5sum | sed 's/^/md5\t/'
}
step listing_before
listing >$w/listing-before.txt
dval listing-before.summary "$(wc -l <$w/listing-before.txt) entries, sha256 $(sha256sum <$w/listing-before.txt | cut -c1-16)"
blob listing-before $w/listing-before.txt
result listing_before PASS "$(wc -l <$w/listing-before.txt) entries"

# ---- b. install ---------------------------------------------------------------------------------
step install
debs=$(ls /opt/cabinet/debs/linetrack_*.deb /opt/cabinet/debs/linetrack-drivesim_*.deb \
  /opt/cabinet/debs/linetrack-robotsim_*.deb)
t=$(now)
dpkg -i $debs >$w/dpkg-install.log 2>&1
rc=$?
dfile dpkg-install.log $w/dpkg-install.log
result dpkg_install "$(verdict $rc)" "dpkg -i of 3 packages: exit $rc in $(secs_since "$t") s"
st=$(dpkg-query -W -f='${Package}=${db:Status-Abbrev} ' linetrack linetrack-drivesim linetrack-robotsim 2>&1)
result dpkg_status "$([ "$(echo "$st" | grep -o '=ii ' | wc -l)" = 3 ] && echo PASS || echo FAIL)" "$st"
# shellcheck disable=SC1091
. /etc/adduser.conf 2>/dev/null
fsu=${FIRST_SYSTEM_UID:-100} lsu=${LAST_SYSTEM_UID:-999}
fsg=${FIRST_SYSTEM_GID:-100} lsg=${LAST_SYSTEM_GID:-999}
pw=$(getent passwd linetrack)
IFS=: read -r _ _ lt_uid lt_gid _ lt_home lt_shell <<<"$pw"
gr=$(getent group linetrack)
gr_gid=$(echo "$gr" | cut -d: -f3)
ok=1
[ -n "$pw" ] && [ "$lt_uid" -ge "$fsu" ] && [ "$lt_uid" -le "$lsu" ] || ok=0
[ "$lt_home" = /var/lib/linetrack ] || ok=0
case "$lt_shell" in */nologin | */false) ;; *) ok=0 ;; esac
result user "$([ $ok = 1 ] && echo PASS || echo FAIL)" \
  "passwd '$pw' (system uids $fsu..$lsu); shadow $(getent shadow linetrack | cut -d: -f2)"
ok=1
[ -n "$gr" ] && [ "$gr_gid" = "$lt_gid" ] && [ "$gr_gid" -ge "$fsg" ] && [ "$gr_gid" -le "$lsg" ] || ok=0
result group "$([ $ok = 1 ] && echo PASS || echo FAIL)" "group '$gr', primary gid of the user $lt_gid"
groups=$(id -nG linetrack 2>&1)
ok=1
for g in linetrack video; do echo " $groups " | grep -q " $g " || ok=0; done
result user_groups "$([ $ok = 1 ] && echo PASS || echo FAIL)" "id -nG linetrack: $groups; video: $(getent group video)"
sd=$(stat -c '%U:%G %a %F' /var/lib/linetrack 2>&1)
result state_dir "$([ "$sd" = "linetrack:linetrack 750 directory" ] && echo PASS || echo FAIL)" "/var/lib/linetrack: $sd"
man=$(man -w linetrack 2>&1)
ok=1
[ -f /usr/share/man/man1/linetrack.1.gz ] || ok=0
[ "$man" = /usr/share/man/man1/linetrack.1.gz ] || ok=0
for p in linetrack-drivesim linetrack-robotsim; do man -w $p >/dev/null 2>&1 || ok=0; done
result man_page "$([ $ok = 1 ] && echo PASS || echo FAIL)" "man -w linetrack: $man; drivesim, robotsim: $(man -w linetrack-drivesim linetrack-robotsim 2>&1 | tr '\n' ' ')"
man 1 linetrack 2>/dev/null | head -5 >$w/man-head.txt
dfile man-head $w/man-head.txt
# The units as installed (Documentation= man: pages are checked too: man-db is installed).
systemd-analyze verify linetrack@sim-paper.service linetrack-drivesim@sim-paper.service >$w/verify.log 2>&1
rc=$?
result units_verify "$([ $rc = 0 ] && [ ! -s $w/verify.log ] && echo PASS || echo FAIL)" \
  "systemd-analyze verify linetrack@sim-paper linetrack-drivesim@sim-paper: exit $rc, $(oneline <$w/verify.log)"
# Installed, not enabled nor started (a service that moves a robot is started by its operator).
en="$(systemctl is-enabled linetrack@sim-paper.service 2>&1) $(systemctl is-enabled linetrack-drivesim@sim-paper.service 2>&1)"
# (cabinet-deploy.service orders itself after three of them: loaded, inactive.)
act=$(systemctl list-units --all --plain --no-legend 'linetrack*' 2>&1 | awk '$3 != "inactive" {print $1 "=" $3 "/" $4}' | tr '\n' ' ')
result not_started "$([ "$en" = "disabled disabled" ] && [ -z "$act" ] && echo PASS || echo FAIL)" \
  "is-enabled: $en; units not inactive: ${act:-none}"
[ -f /lib/udev/rules.d/60-linetrack.rules ]
result udev_rule "$(verdict $?)" "/lib/udev/rules.d/60-linetrack.rules installed"

# ---- c. doctor as root, as user linetrack, and with the unit's rights ---------------------------
step doctor
linetrack doctor -c /etc/linetrack/sim-paper.yaml --probe 2 --json >$w/doctor-root.json 2>$w/doctor-root.err
rc=$?
dfile doctor.root.json $w/doctor-root.json
dval doctor.root.exit "$rc"
result doctor_root_ran "$([ -s $w/doctor-root.json ] && echo PASS || echo FAIL)" "exit $rc (FAIL findings under TCG are data), stderr: $(oneline <$w/doctor-root.err)"
runuser -u linetrack -- linetrack doctor -c /etc/linetrack/sim-paper.yaml --probe 2 --json \
  >$w/doctor-user.json 2>$w/doctor-user.err
rc=$?
dfile doctor.user.json $w/doctor-user.json
dval doctor.user.exit "$rc"
result doctor_user_ran "$([ -s $w/doctor-user.json ] && echo PASS || echo FAIL)" "runuser -u linetrack: exit $rc, stderr: $(oneline <$w/doctor-user.err)"
# The unit's user, rights and limits (its own lines, by systemd-run), not its sandbox.
systemd-run --quiet --wait --pipe --collect -p User=linetrack -p Group=linetrack \
  -p SupplementaryGroups=video -p "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK" \
  -p "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK" -p LimitRTPRIO=99 -p LimitMEMLOCK=infinity \
  -p NoNewPrivileges=yes linetrack doctor -c /etc/linetrack/sim-paper.yaml --probe 2 --json \
  >$w/doctor-unit.json 2>$w/doctor-unit.err
rc=$?
dfile doctor.unit.json $w/doctor-unit.json
dval doctor.unit.exit "$rc"
result doctor_unit_ran "$([ -s $w/doctor-unit.json ] && echo PASS || echo FAIL)" "systemd-run with the unit's User/caps/limits: exit $rc, stderr: $(oneline <$w/doctor-unit.err)"

# ---- the running service, seen from outside through /proc ---------------------------------------
want_caps=cap_ipc_lock,cap_sys_nice
if injected extra-cap; then
  extra_cap_conf=$'AmbientCapabilities=CAP_NET_RAW\nCapabilityBoundingSet=CAP_NET_RAW'
else
  extra_cap_conf=
fi
capset() { capsh --decode="$(awk -v k="$2:" '$1 == k {print $2}' "$1")" | sed 's/.*=//'; }
thread_sched() {  # /proc/PID/task/TID/stat -> "policy rt_priority" (fields 41 and 40)
  sed 's/^.*) //' "$1" | awk '{print $39 " " $38}'
}
# name pid caps loop(yes|no) [expected priority]
inspect() {
  local n=$1 pid=$2 caps=$3 loop=$4 prio=${5:-80} s=/proc/$2/status uid ok tid t c
  if [ -z "$pid" ] || [ "$pid" = 0 ] || [ ! -r "$s" ]; then
    result "${n}_proc" FAIL "no main process (pid '$pid')"
    return
  fi
  grep -E '^(Name|Uid|Gid|Groups|VmLck|VmRSS|Threads|NoNewPrivs|Cap[A-Za-z]+|Seccomp):' "$s" >$w/$n.status
  dfile "$n.status" $w/$n.status
  uid=$(id -u linetrack)
  ok=$(awk -v u="$uid" '$1 == "Uid:" {print ($2 == u && $3 == u && $4 == u && $5 == u) ? 1 : 0}' "$s")
  result "${n}_uid" "$([ "$ok" = 1 ] && echo PASS || echo FAIL)" "$(grep -E '^(Uid|Gid|Groups):' "$s" | oneline) (linetrack: uid $uid, video gid $(getent group video | cut -d: -f3))"
  : >$w/$n.threads
  tid=
  for t in /proc/$pid/task/*; do
    c=$(cat "$t/comm" 2>/dev/null) || continue
    echo "${t##*/} $c $(thread_sched "$t/stat") $(chrt -p "${t##*/}" 2>/dev/null | tr '\n' ' ')" >>$w/$n.threads
    [ "$c" = lt-loop ] && tid=${t##*/}
  done
  dfile "$n.threads" $w/$n.threads
  if [ "$loop" = yes ]; then
    if [ -n "$tid" ]; then
      local ps
      ps=$(thread_sched /proc/$pid/task/$tid/stat)
      result "${n}_loop_fifo" "$([ "$ps" = "1 $prio" ] && echo PASS || echo FAIL)" \
        "thread lt-loop (tid $tid): policy/rt_priority $ps (1 = SCHED_FIFO; want 1 $prio); $(chrt -p "$tid" | oneline)"
    else
      result "${n}_loop_fifo" FAIL "no thread named lt-loop: $(oneline <$w/$n.threads)"
    fi
    local lck
    lck=$(awk '$1 == "VmLck:" {print $2}' "$s")
    result "${n}_vmlck" "$([ "${lck:-0}" -gt 0 ] && echo PASS || echo FAIL)" "VmLck ${lck:-?} kB, $(grep VmRSS "$s" | oneline)"
  fi
  local e p a i b
  e=$(capset "$s" CapEff) p=$(capset "$s" CapPrm) a=$(capset "$s" CapAmb) i=$(capset "$s" CapInh) b=$(capset "$s" CapBnd)
  ok=1
  for x in "$e" "$p" "$a" "$b"; do [ "$x" = "$caps" ] || ok=0; done
  result "${n}_caps" "$([ $ok = 1 ] && echo PASS || echo FAIL)" "CapEff=$e CapPrm=$p CapAmb=$a CapBnd=$b CapInh=$i (want $caps)"
  if [ -n "$tid" ]; then
    e=$(capset /proc/$pid/task/$tid/status CapEff)
    result "${n}_loop_caps" "$([ "$e" = "$caps" ] && echo PASS || echo FAIL)" "lt-loop's CapEff=$e (want $caps)"
  fi
  local nnp
  nnp=$(awk '$1 == "NoNewPrivs:" {print $2}' "$s")
  result "${n}_nonewprivs" "$([ "$nnp" = 1 ] && echo PASS || echo FAIL)" "NoNewPrivs=$nnp"
}
# unit pid: how a stopped unit ended; ended_ok: a controlled stop, Result=success and exit 0.
end_props() {
  echo "Result=$(prop "$1" Result) ExecMainStatus=$(prop "$1" ExecMainStatus) ExecMainCode=$(prop "$1" ExecMainCode) ExecMainPID=$(prop "$1" ExecMainPID) (started as $2) ActiveState=$(prop "$1" ActiveState)"
}
ended_ok() {
  # ExecMainCode 1 = CLD_EXITED; the PID shows the properties are this run's, not a new unit's.
  [ "$(prop "$1" Result)" = success ] && [ "$(prop "$1" ExecMainStatus)" = 0 ] &&
    [ "$(prop "$1" ExecMainCode)" = 1 ] && [ "$(prop "$1" ExecMainPID)" = "$2" ]
}

# ---- d. the service on the simulated cell -------------------------------------------------------
step service_sim
mkdir -p /etc/systemd/system/linetrack@.service.d
cat >/etc/systemd/system/linetrack@.service.d/test.conf <<EOT
# The deploy test's run: the shipped command, 30 s long.
[Service]
ExecStart=
ExecStart=/usr/bin/linetrack run --realtime --require-rt -c /etc/linetrack/%i.yaml --duration 30
$extra_cap_conf
EOT
systemctl daemon-reload
u=linetrack@sim-paper.service
t=$(now)
systemctl start $u
rc=$?
start_s=$(secs_since "$t")
pid=$(prop $u MainPID)
inv=$(prop $u InvocationID)
result sim_start "$(verdict $rc)" "systemctl start $u (Type=notify: returns at READY): exit $rc after $start_s s; $(prop $u ActiveState)/$(prop $u SubState) StatusText='$(prop $u StatusText)'; ExecStart: $(prop $u ExecStart | grep -o 'argv\[\]=[^;]*')"
say "DEPLOY-TIME sim_start_to_ready $start_s"
inspect sim "$pid" "$want_caps" yes 80
sleep 4
result sim_running "$([ "$(prop $u ActiveState)" = active ] && echo PASS || echo FAIL)" "after 4 s more: $(prop $u ActiveState)/$(prop $u SubState), NRestarts $(prop $u NRestarts)"
t=$(now)
systemctl stop $u
rc=$?
stop_s=$(secs_since "$t")
say "DEPLOY-TIME sim_stop $stop_s"
e=$(end_props $u "$pid")
result sim_stop "$([ $rc = 0 ] && ended_ok $u "$pid" && echo PASS || echo FAIL)" "systemctl stop: exit $rc after $stop_s s; $e"
wait_for 5 journal_has "$inv" "Stopped $u"
journal "$inv" >$w/sim.journal
blob sim.journal $w/sim.journal
ok=1
grep -qF "stopped by signal (controlled stop)" $w/sim.journal || ok=0
grep -qF "real time         SCHED_FIFO + mlockall" $w/sim.journal || ok=0
grep -qF "$u: Deactivated successfully." $w/sim.journal || ok=0
grep -qiE "timed out|SIGKILL|Main process exited" $w/sim.journal && ok=0
result sim_summary "$([ $ok = 1 ] && echo PASS || echo FAIL)" \
  "journal of the run: $(grep -E '^  (end|real time|overruns) |Deactivated|Main process exited|timed out' $w/sim.journal | oneline)"

# ---- e. CANopen over vcan0 against the drive simulator in its own unit --------------------------
step vcan
modprobe vcan
rc=$?
ip link add dev vcan0 type vcan && ip link set vcan0 up
rc2=$?
result vcan0 "$([ $rc = 0 ] && [ $rc2 = 0 ] && echo PASS || echo FAIL)" \
  "modprobe vcan: $rc; ip link: $rc2; $(ip -d link show vcan0 2>&1 | oneline | cut -c1-200); modules: $(lsmod | awk 'NR > 1 {print $1}' | tr '\n' ' ')"
# The cell with CiA 402 drives: the shipped simulated cell, robot.interface canopen on vcan0
# (robot.canopen.interface's default, written out), the TPDOs given 70 % of the period as in the
# target test (tests/target/guest-tests.sh). TCG with a loaded host stalls the whole guest now and
# then (measured: 84 ms, 4 periods, with the drive simulator at SCHED_FIFO 90), which the
# defaults (3 missed TPDOs in a row, 150 ms heartbeat timeout) take for dead drives: this test is
# about the service, not the emulator's timing, so 0.5 s of silence are tolerated. The camera is
# the ideal one on a plain surface and the arm the linear one, as in the target stage (tests/target/guest-tests.sh): under TCG the shipped
# camera's flaws cost the guest's CPU (compute p99 11 ms of the 20 ms period measured), and the
# late TPDOs that follow cost frames (CI once: vision lost at tick 17 of the watchdog run).
sed -e '/^robot:/a\  interface: canopen\n  canopen:\n    interface: vcan0\n    tpdo_deadline_fraction: 0.7\n    missed_tpdo_limit: 25\n    heartbeat_timeout_ms: 1000' \
  -e 's/^\(  distortion:\).*/\1 [0, 0, 0, 0]/' -e 's/^\(    distortion_error:\).*/\1 [0, 0, 0, 0]/' \
  -e 's/^\(    vignetting:\).*/\1 0/' -e 's/^\(    illumination_gradient:\).*/\1 0/' \
  -e 's/^\(    background_texture:\).*/\1 0/' -e 's/^\(    texture:\).*/\1 0/' \
  -e 's/^\(    width_variation:\).*/\1 0/' -e 's/^\(    glints_per_m:\).*/\1 0/' \
  -e 's/^\(    gaps_m:\).*/\1 []/' -e 's/^\(    crossings:\).*/\1 []/' \
  -e 's/^\(    model:\) mujoco/\1 linear/' \
  -e 's#^\(  feedforward_file: .*feedforward/sim-paper\)-mujoco\.yaml#\1.yaml#' \
  /etc/linetrack/sim-paper.yaml >/etc/linetrack/vcan.yaml
dfile vcan.yaml.robot <(sed -n '/^robot:/,/^  dh:/p' /etc/linetrack/vcan.yaml)
linetrack doctor -c /etc/linetrack/vcan.yaml --probe 0 --json >$w/doctor-vcan.json 2>&1
dfile doctor.vcan.json $w/doctor-vcan.json
# CAN raw sockets need no capability: send and receive as user linetrack without any.
runuser -u linetrack -- sh -c 'grep CapEff /proc/self/status' >$w/nocap.txt 2>&1
runuser -u linetrack -- timeout 10 candump -n 1 vcan0 >$w/candump-user.txt 2>&1 &
cd_pid=$!
sleep 1
runuser -u linetrack -- cansend vcan0 123#DEADBEEF >$w/cansend-user.txt 2>&1
rc=$?
wait $cd_pid
rc2=$?
result can_raw_unprivileged "$([ $rc = 0 ] && [ $rc2 = 0 ] && grep -q DE $w/candump-user.txt && echo PASS || echo FAIL)" \
  "as linetrack ($(oneline <$w/nocap.txt)): cansend exit $rc, candump exit $rc2 got '$(oneline <$w/candump-user.txt)' $(oneline <$w/cansend-user.txt)"
# The drive simulator's unit starts it at SCHED_FIFO 90 (--priority 90) with its own
# CAP_SYS_NICE; nothing is added here: the unit as shipped must be enough.
systemctl daemon-reload
ds=linetrack-drivesim@vcan.service
u=linetrack@vcan.service
systemctl start $ds
dinv=$(prop $ds InvocationID)
wait_for 20 journal_has "$dinv" "six drives on vcan0"
result drivesim_start "$(verdict $?)" "$ds: $(prop $ds ActiveState)/$(prop $ds SubState); $(journal "$dinv" | head -3 | oneline)"
dspid=$(prop $ds MainPID)
inspect drivesim "$dspid" cap_sys_nice no
ps=$(thread_sched /proc/$dspid/stat)
result drivesim_fifo "$([ "$ps" = "1 90" ] && echo PASS || echo FAIL)" "main thread policy/rt_priority $ps (want 1 90: --priority 90 with the unit's CAP_SYS_NICE)"
t=$(now)
systemctl start $u
rc=$?
start_s=$(secs_since "$t")
pid=$(prop $u MainPID)
inv=$(prop $u InvocationID)
say "DEPLOY-TIME vcan_start_to_ready $start_s"
result vcan_start "$(verdict $rc)" "systemctl start $u: exit $rc after $start_s s; $(prop $u ActiveState)/$(prop $u SubState)"
inspect vcan "$pid" "$want_caps" yes 80
sleep 8
ok=1
[ "$(prop $u ActiveState)" = active ] && [ "$(prop $ds ActiveState)" = active ] || ok=0
result vcan_running "$([ $ok = 1 ] && echo PASS || echo FAIL)" "after 8 s more: $u $(prop $u ActiveState)/$(prop $u SubState), $ds $(prop $ds ActiveState)"
t=$(now)
systemctl stop $u
rc=$?
say "DEPLOY-TIME vcan_stop $(secs_since "$t")"
e=$(end_props $u "$pid")
result vcan_stop "$([ $rc = 0 ] && ended_ok $u "$pid" && echo PASS || echo FAIL)" "exit $rc; $e"
systemctl stop $ds
rc=$?
e=$(end_props $ds "$dspid")
result drivesim_stop "$([ $rc = 0 ] && ended_ok $ds "$dspid" && echo PASS || echo FAIL)" "exit $rc; $e"
wait_for 5 journal_has "$inv" "Stopped $u"
wait_for 5 journal_has "$dinv" "Stopped $ds"
journal "$inv" >$w/vcan.journal
journal "$dinv" >$w/drivesim.journal
blob vcan.journal $w/vcan.journal
blob drivesim.journal $w/drivesim.journal
cycles=$(grep -oE '^  CANopen +[0-9]+ cycles' $w/vcan.journal | grep -oE '[0-9]+' | head -1)
syncs=$(grep -oE 'linetrack-drivesim: [0-9]+ SYNCs' $w/drivesim.journal | grep -oE '[0-9]+' | tail -1)
ok=1
grep -qF "stopped by signal (controlled stop)" $w/vcan.journal || ok=0
grep -qF "robot fault       none" $w/vcan.journal || ok=0
[ "${cycles:-0}" -ge 200 ] && [ "${syncs:-0}" -ge 200 ] || ok=0
result vcan_progress "$([ $ok = 1 ] && echo PASS || echo FAIL)" \
  "master: ${cycles:-no} CANopen cycles; drive simulator: ${syncs:-no} SYNCs (want >= 200 each, 10 s at 20 ms is 500); $(grep -E '^  (end|robot fault|drives moved on) ' $w/vcan.journal | oneline)"
dval vcan.canopen "$(grep -E '^  (CANopen|    joint|drives moved|robot fault|end|overruns|real time|wake-up|compute)' $w/vcan.journal)"
dval drivesim.report "$(grep 'SYNCs' $w/drivesim.journal | tail -1)"
viol=$(grep 'SYNCs' $w/drivesim.journal | tail -1 | grep -oE '[0-9]+ (setpoint|reaction) limit violations' | awk '{s += $1} END {print s + 0}')
result vcan_drives_clean "$([ -n "$syncs" ] && [ "$viol" = 0 ] && echo PASS || echo FAIL)" "limit violations the drives saw: $viol"

# ---- f. a V4L2 camera and a GPIO trigger with the unit's rights ---------------------------------
# vivid (a capture node) and gpio-sim (a chip of 8 lines) appear after the package is installed:
# udev gives /dev/video* to group video (Debian's rule) and the chip to group linetrack (the
# package's 60-linetrack.rules). doctor, run with the unit's user, groups, capabilities and
# limits, opens both as the loop does (format and size set, buffers mapped; the trigger's output
# line requested low and the strobe line for edges): what it needs is measured, not assumed.
# The same as a user in neither group must fail, by name.
step devices
modprobe vivid n_devs=1 node_types=0x1 num_inputs=1 input_types=0x3
rc=$?
modprobe gpio-sim
rc2=$?
g=/sys/kernel/config/gpio-sim/lt
mountpoint -q /sys/kernel/config || mount -t configfs none /sys/kernel/config
mkdir $g $g/bank0 && echo 8 >$g/bank0/num_lines && echo 1 >$g/live
rc3=$?
udevadm settle -t 10
chip=$(cat $g/bank0/chip_name 2>/dev/null)
vdev=$(for v in /sys/class/video4linux/video*; do grep -q vivid "$v/name" 2>/dev/null && echo /dev/$(basename "$v") && break; done)
result devices_present "$([ $rc = 0 ] && [ $rc2 = 0 ] && [ $rc3 = 0 ] && [ -n "$chip" ] && [ -c "/dev/$chip" ] && [ -n "$vdev" ] && echo PASS || echo FAIL)" \
  "modprobe vivid: $rc, gpio-sim: $rc2, chip: $rc3 ($chip); $(ls -l /dev/$chip $vdev 2>&1 | awk '{print $1, $4, $NF}' | oneline)"
result devices_groups "$([ "$(stat -c %G "/dev/$chip" 2>/dev/null)" = linetrack ] && [ "$(stat -c %G "$vdev" 2>/dev/null)" = video ] && echo PASS || echo FAIL)" \
  "/dev/$chip group $(stat -c '%G mode %a' "/dev/$chip" 2>&1), $vdev group $(stat -c '%G mode %a' "$vdev" 2>&1)"
devset="--set camera.driver=v4l2 --set camera.v4l2.device=$vdev --set camera.v4l2.set_exposure=false
  --set camera.width_px=640 --set camera.height_px=480 --set camera.focal_length_px=[800,800]
  --set camera.principal_point_px=[319.5,239.5] --set trigger.driver=gpiod --set trigger.chip=$chip
  --set trigger.output_line=0 --set trigger.strobe_line=1"
# shellcheck disable=SC2086
systemd-run --quiet --wait --pipe --collect -p User=linetrack -p Group=linetrack \
  -p SupplementaryGroups=video -p "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK" \
  -p "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK" -p LimitRTPRIO=99 -p LimitMEMLOCK=infinity \
  -p NoNewPrivileges=yes linetrack doctor -c /etc/linetrack/sim-paper.yaml $devset --probe 0 --json \
  >$w/doctor-devices.json 2>$w/doctor-devices.err
dfile doctor.devices.json $w/doctor-devices.json
dfile doctor.devices.err $w/doctor-devices.err
# shellcheck disable=SC2086
systemd-run --quiet --wait --pipe --collect -p DynamicUser=yes \
  linetrack doctor -c /etc/linetrack/sim-paper.yaml $devset --probe 0 --json \
  >$w/doctor-nogroups.json 2>$w/doctor-nogroups.err
dfile doctor.nogroups.json $w/doctor-nogroups.json

# ---- g. the watchdog: the loop stalls for good at cycle 50 --------------------------------------
# An instance drop-in; systemd applies the drop-ins of the template's and the instance's
# directories in the order of their file names: this one sorts after test.conf and wins.
step watchdog
mkdir -p /etc/systemd/system/linetrack@vcan.service.d
# The run must reach its stall: frames missed in an emulator stall before it end nothing. At
# 0.7 m/s the look-ahead's 7 steps bounded vision.max_missing_frames, and CI once lost the line
# at tick 29 (a 30 ms cycle under TCG, a gap of 8): at 0.3 m/s the look-ahead is 16 steps and
# 15 frames may be missed.
slow="--set cell.reference.speed_mps=0.3 --set vision.max_missing_frames=15"
stall="--set loop.fault_injection.stall_at_cycle=50 $slow"
injected no-stall && stall="$slow"
cat >/etc/systemd/system/linetrack@vcan.service.d/zz-watchdog.conf <<EOT
# The deploy test's watchdog run: the loop stops at cycle 50, as if stuck in a driver call.
[Service]
ExecStart=
ExecStart=/usr/bin/linetrack run --realtime --require-rt -c /etc/linetrack/%i.yaml --duration 30 $stall
EOT
systemctl daemon-reload
systemctl start $ds
dinv=$(prop $ds InvocationID)
wait_for 20 journal_has "$dinv" "six drives on vcan0"
dspid=$(prop $ds MainPID)
t=$(now)
systemctl start $u
rc=$?
pid=$(prop $u MainPID)
inv=$(prop $u InvocationID)
ready_s=$(secs_since "$t")
wait_for 25 unit_ended $u
gone_s=$(secs_since "$t")
say "DEPLOY-TIME watchdog_start_to_ready $ready_s"
say "DEPLOY-TIME watchdog_start_to_killed $gone_s"
r=$(prop $u Result)
ok=1
[ "$r" = watchdog ] || ok=0
# WatchdogSec=2s: killed a few seconds after the stall (cycle 50, about 1 s after READY).
awk "BEGIN {exit !($gone_s < 12)}" || ok=0
wait_for 5 journal_has "$inv" "Failed with result"
journal "$inv" >$w/watchdog.journal
grep -qF "Watchdog timeout" $w/watchdog.journal || ok=0
result watchdog "$([ $ok = 1 ] && echo PASS || echo FAIL)" \
  "want Result=watchdog within 12 s of the start and 'Watchdog timeout' in the journal; start exit $rc (READY after $ready_s s), ended after $gone_s s: Result=$r ActiveState=$(prop $u ActiveState) ExecMainCode=$(prop $u ExecMainCode) ExecMainStatus=$(prop $u ExecMainStatus) ExecMainPID=$(prop $u ExecMainPID) (started as $pid); journal: $(grep -E 'Watchdog timeout|Killing|Main process exited|Failed with result|stall' $w/watchdog.journal | oneline); ExecStart: $(prop $u ExecStart | grep -o 'argv\[\]=[^;]*')"
blob watchdog.journal $w/watchdog.journal
# The drives after their master went silent: a few seconds on their own, then the report.
sleep 3
systemctl stop $ds
rc=$?
e=$(end_props $ds "$dspid")
wait_for 5 journal_has "$dinv" "Stopped $ds"
journal "$dinv" >$w/drivesim-wd.journal
blob drivesim-wd.journal $w/drivesim-wd.journal
rep=$(grep 'SYNCs' $w/drivesim-wd.journal | tail -1)
dval drivesim.after_watchdog "$rep"
syncs=$(echo "$rep" | grep -oE '[0-9]+ SYNCs' | grep -oE '^[0-9]+')
held=$(echo "$rep" | grep -oE '[0-9]+ periods without SYNC' | grep -oE '^[0-9]+')
braked=$(echo "$rep" | grep -oE '[0-9]+ braking' | grep -oE '^[0-9]+')
viol=$(echo "$rep" | grep -oE '[0-9]+ (setpoint|reaction) limit violations' | awk '{s += $1} END {print s + 0}')
states=$(echo "$rep" | grep -oE 'node [0-9]+ [a-z ]+;' | sort | uniq -c | sed 's/^ *//' | tr '\n' ' ')
watched=$(echo "$rep" | grep -oE '[0-9]+ by the SYNC watch' | grep -oE '^[0-9]+')
# The stalled loop sends no SYNC after cycle 50: the drive simulator must have seen the master
# go silent there (a few more: the cycles in flight), and its drives' own SYNC watch must have
# run their periods since (extrapolate, then brake to rest on the quick-stop ramp, within the
# limits): at least 100 of the ~250 periods of those seconds, some of them braking.
result watchdog_drives "$([ $rc = 0 ] && ended_ok $ds "$dspid" && [ "${syncs:-0}" -ge 50 ] && [ "${syncs:-0}" -le 60 ] && [ "$viol" = 0 ] && [ "${watched:-0}" -ge 100 ] && [ "${braked:-0}" -ge 1 ] && echo PASS || echo FAIL)" \
  "drive simulator: ${syncs:-?} SYNCs (the master silent from its stall at cycle 50), then ${held:-?} periods without SYNC (${watched:-?} by its SYNC watch), ${braked:-?} drive periods braking, $viol limit violations; drives at the end: $states; stopped: exit $rc ($e)"
systemctl reset-failed $u

# ---- h. purge -----------------------------------------------------------------------------------
step purge
systemctl stop 'linetrack@*.service' 'linetrack-drivesim@*.service'
systemctl reset-failed 'linetrack*' 2>/dev/null
ls -la /var/lib/linetrack >$w/statedir.txt 2>&1
dfile statedir.before_purge $w/statedir.txt
# One cell left running into the purge: the package's prerm must stop it under control (the arm
# braked to rest, exit 0). Started with the test's 30 s run; the drop-ins go before the purge (a
# running service keeps the command it was started with).
u=linetrack@sim-paper.service
systemctl start $u
pid=$(prop $u MainPID)
inv=$(prop $u InvocationID)
rm -rf /etc/systemd/system/linetrack@.service.d /etc/systemd/system/linetrack@vcan.service.d \
  /etc/systemd/system/linetrack-drivesim@.service.d
rm -f /etc/linetrack/vcan.yaml
ip link del vcan0
systemctl daemon-reload
running="$(prop $u ActiveState)/$(prop $u SubState)"
t=$(now)
dpkg --purge linetrack-robotsim linetrack-drivesim linetrack >$w/dpkg-purge.log 2>&1
rc=$?
dfile dpkg-purge.log $w/dpkg-purge.log
result dpkg_purge "$(verdict $rc)" "exit $rc in $(secs_since "$t") s"
wait_for 5 journal_has "$inv" "Stopped $u"
journal "$inv" >$w/prerm.journal
blob prerm.journal $w/prerm.journal
e=$(end_props $u "$pid")
ok=1
[ "$running" = active/running ] || ok=0
grep -qF "stopped by signal (controlled stop)" $w/prerm.journal || ok=0
grep -qF "$u: Deactivated successfully." $w/prerm.journal || ok=0
grep -qiE "timed out|SIGKILL|Main process exited" $w/prerm.journal && ok=0
result prerm_stops_running "$([ $ok = 1 ] && echo PASS || echo FAIL)" \
  "$u was $running when dpkg --purge began; then $e; journal: $(grep -E '^  end |Deactivated|Main process exited|timed out|Stopping' $w/prerm.journal | oneline)"
left=$(dpkg-query -W -f='${Package}=${db:Status-Abbrev} ' 'linetrack*' 2>/dev/null)
result purge_dpkg_status "$([ -z "$left" ] && echo PASS || echo FAIL)" "dpkg knows: ${left:-nothing}"
result purge_user "$(getent passwd linetrack >/dev/null && echo FAIL || echo PASS)" "passwd: '$(getent passwd linetrack)'; shadow: '$(getent shadow linetrack)'"
result purge_group "$(getent group linetrack >/dev/null && echo FAIL || echo PASS)" "group: '$(getent group linetrack)'; gshadow: '$(getent gshadow linetrack)'; video: $(getent group video)"
ok=1
for d in /etc/linetrack /var/lib/linetrack /usr/share/linetrack /usr/share/doc/linetrack; do [ -e $d ] && ok=0; done
result purge_dirs "$([ $ok = 1 ] && echo PASS || echo FAIL)" "$(ls -d /etc/linetrack /var/lib/linetrack /usr/share/linetrack /usr/share/doc/linetrack 2>&1 | oneline)"
# Still referenced by cabinet-deploy.service's After=: they must be not-found, inactive.
units=$(systemctl list-units --all --plain --no-legend 'linetrack*' 2>&1 | awk '$2 != "not-found" || $3 != "inactive" {print $1 "=" $2 "/" $3 "/" $4}' | tr '\n' ' ')
files=$(systemctl list-unit-files --plain --no-legend 'linetrack*' 2>&1 | tr '\n' ' ')
result purge_units "$([ -z "$units" ] && [ -z "$files" ] && echo PASS || echo FAIL)" "units: ${units:-none}; unit files: ${files:-none}"
listing >$w/listing-after.txt
blob listing-after $w/listing-after.txt
diff $w/listing-before.txt $w/listing-after.txt >$w/listing.diff
dval listing.diff.lines "$(grep -c '^[<>]' $w/listing.diff)"
blob listing.diff $w/listing.diff
dfile listing.diff $w/listing.diff

# ---- the end ------------------------------------------------------------------------------------
step journal
journalctl --no-pager -b -o short-monotonic >$w/journal.txt 2>&1
blob journal $w/journal.txt
step end
say "DEPLOY-DONE $(secs_since "$T0")"
exit 0
