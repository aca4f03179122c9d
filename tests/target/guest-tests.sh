#!/bin/sh
# Runs inside the emulated PREEMPT_RT target (busybox, real kernel drivers). Prints one
# "TARGET-RESULT <name> PASS|FAIL <detail>" line per test; the host (scripts/target.sh) decides.
# The vcan0 capture goes to the second serial port for the host's tshark check.
# The shipped cell with the ideal camera on a plain surface and the linear arm: under TCG the shipped camera's flaws (the lens' table,
# the per-pixel uneven light) cost the emulated loop and cameras their rate (measured once: the
# served V4L2 camera delivered 24 of 45 untriggered frames, 1.0 mm mean path error; more stalls
# in the CANopen runs), and the MuJoCo arm's 40 physics steps a cycle add to it. The stage tests the drivers and the RT path; the image's
# and the arm's realism are the host's tests'. Beside the shipped file: its relative paths (the feedforward model) hold.
sed -e 's/^\(  distortion:\).*/\1 [0, 0, 0, 0]/' -e 's/^\(    distortion_error:\).*/\1 [0, 0, 0, 0]/' \
  -e 's/^\(    vignetting:\).*/\1 0/' -e 's/^\(    illumination_gradient:\).*/\1 0/' \
  -e 's/^\(    background_texture:\).*/\1 0/' -e 's/^\(    texture:\).*/\1 0/' \
  -e 's/^\(    width_variation:\).*/\1 0/' -e 's/^\(    glints_per_m:\).*/\1 0/' \
  -e 's/^\(    gaps_m:\).*/\1 []/' -e 's/^\(    crossings:\).*/\1 []/' \
  -e 's/^\(    model:\) mujoco/\1 linear/' \
  -e 's#^\(  feedforward_file: .*feedforward/sim-paper\)-mujoco\.yaml#\1.yaml#' \
  /cfg/sim-paper.yaml >/cfg/sim-paper-ideal.yaml
cfg=/cfg/sim-paper-ideal.yaml
probe=/lib/liblinetrack_alloc_probe_preload.so
result() { echo "TARGET-RESULT $1 $2 $3"; }
kernel_rt=$(cat /sys/kernel/realtime 2>/dev/null || echo 0)
result kernel "$([ "$kernel_rt" = 1 ] && echo PASS || echo FAIL)" "realtime=$kernel_rt $(uname -r)"

# TCG is no real-time machine: a guest stall (host load, translation) can skip a slot of the
# loop or delay the drive simulator. Every test runs once and is judged as it ran: the drives'
# missing-setpoint reaction (extrapolate, then brake on the quick-stop ramp) makes a skipped slot
# a motion within the limits, the master continues from where it took the drives, and the drive
# simulator judges what its drives followed (the master's setpoints and its own reactions) apart.
# Fault injection for the checks themselves: /cfg/closed-loop-extra (scripts/target.sh writes it
# from LINETRACK_TARGET_INJECT_JUMP) adds options to the closed loop's run.
extra=$(cat /cfg/closed-loop-extra 2>/dev/null)

# 1. Closed loop over vcan0: the CANopen master in `linetrack run` against the drive simulator
#    in another process, the simulated camera; >= 2000 cycles of 20 ms.
cd /tmp
# The same run with the simulated arm first, for the tracking comparison.
linetrack run --realtime -c $cfg --duration 41 --json >/tmp/sim.json 2>/dev/null
echo "TARGET-FILE sim.json $(cat /tmp/sim.json)"
num() { grep -o "\"$2\":[0-9.e+-]*" "$1" | head -1 | cut -d: -f2; }
# Only the tracking comparison is repeated (at most 3 attempts), and only after a run whose loop
# skipped slots: the simulated camera renders from the positions the drives report, and during a
# stall they report none while they move on by their reaction, so the images of those slots show
# the arm where it was (a rig artifact, not the product's). Every attempt's limit violations and
# faults count (the host checks each attempt's drive simulator report).
attempt=0
while :; do
  attempt=$((attempt + 1))
  rm -f /tmp/candump-*.log
  # The capture runs at normal priority beside the real-time loop and drive simulator: a 16 MB
  # socket buffer (SO_RCVBUFFORCE, root) rides out the emulator's long stalls of it (the default
  # ~200 frames overflowed once in 2 s without a turn), and -d writes any frame it still lost
  # into the log (DROPCOUNT), so a gap in the capture is never read as the master's.
  candump -l -d -r 16777216 vcan0 >/dev/null 2>&1 &
  dump=$!
  linetrack-drivesim --priority 90 --late-after 0.7 -c $cfg 2>/tmp/drivesim.err &
  sim=$!
  sleep 1
  # TCG is slow and jittery: the TPDOs get 70 % of the 20 ms period (a missing one makes the
  # cycle wait that long, and the rest of the cycle must still fit: 6 ms under TCG).
  # shellcheck disable=SC2086
  # With the allocation probe: every allocator call of the loop thread counted (0 expected).
  rm -f /tmp/alloc-canopen.txt
  LD_PRELOAD=$probe LINETRACK_ALLOC_REPORT=/tmp/alloc-canopen.txt \
    linetrack run --realtime --require-rt -c $cfg --set robot.interface=canopen \
    --set robot.canopen.tpdo_deadline_fraction=0.7 --duration 41 $extra \
    --json >/tmp/canopen.json 2>/tmp/canopen.err
  rc=$?
  sleep 0.2
  kill $sim $dump 2>/dev/null
  wait $sim 2>/dev/null
  wait $dump 2>/dev/null
  echo "TARGET-DRIVESIM closed_loop_$attempt $(tail -1 /tmp/drivesim.err)"
  a=$(num /tmp/canopen.json mean_path_error_mm)
  b=$(num /tmp/sim.json mean_path_error_mm)
  skipped=$(num /tmp/canopen.json skipped_slots)
  awk "BEGIN { exit !(\"$a\" != \"\" && $a <= 3 * $b + 0.05) }" 2>/dev/null && break
  [ "${skipped:-0}" -gt 0 ] && [ $attempt -lt 3 ] || break
  echo "TARGET-ATTEMPT closed_loop $attempt: mean path error $a mm vs $b mm all-sim after $skipped skipped slots"
done
echo "TARGET-FILE canopen.json $(cat /tmp/canopen.json)"
echo "TARGET-FILE alloc-canopen $(cat /tmp/alloc-canopen.txt 2>/dev/null)"
echo "TARGET-FILE canopen.err $(tr '\n' ' ' </tmp/canopen.err)"
echo "TARGET-FILE drivesim.err $(tr '\n' ' ' </tmp/drivesim.err)"
echo "TARGET-FILE closed_loop.extra $extra"
result closed_loop "$([ $rc = 0 ] && echo PASS || echo FAIL)" "exit=$rc"
echo "TARGET-FILE closed_loop.attempts $attempt"
mv /tmp/candump-*.log /tmp/candump.log 2>/dev/null

# 3. Faults over vcan0: each a short run against a drive simulator told to misbehave at SYNC 60
#    (1.2 s in, the arm at full speed on the line); the loop must end in a controlled stop
#    reported by name (exit 1), one lost TPDO must be survived (exit 0). The drive simulator
#    checks every setpoint its drives followed (targets, holds, the quick-stop ramp).
fault_run() {  # name, drivesim options, [command run meanwhile], [linetrack options]
  # shellcheck disable=SC2086
  linetrack-drivesim --priority 90 --late-after 0.3 -c $cfg $2 2>/tmp/ds-$1.err &
  ds=$!
  sleep 1
  mw=
  if [ -n "$3" ]; then
    # Its last step must not outlive this run (it would take the next run's link down): the
    # subshell is ended first, then what it waits for (its pid in /tmp/mw.pid).
    rm -f /tmp/mw.pid
    sh -c "$3" &
    mw=$!
  fi
  # A missed TPDO makes the cycle wait for the deadline, and the rest of the cycle must still
  # fit before the next SYNC: under TCG that rest (the simulated camera renders in the loop
  # thread) takes up to ~12 ms while the arm moves, so the TPDOs get 30 % here (the drive
  # simulator answers within ~1.5 ms).
  # shellcheck disable=SC2086
  linetrack run --realtime --require-rt -c $cfg --set robot.interface=canopen \
    --set robot.canopen.tpdo_deadline_fraction=0.3 --duration 4 $4 --json >/tmp/f-$1.json \
    2>/tmp/f-$1.err
  code=$?
  kill $ds 2>/dev/null
  wait $ds 2>/dev/null
  if [ -n "$mw" ]; then
    kill $mw 2>/dev/null
    wait $mw 2>/dev/null
    [ -f /tmp/mw.pid ] && kill "$(cat /tmp/mw.pid)" 2>/dev/null
  fi
  ip link set vcan0 up
  echo "TARGET-FILE f-$1.err $(tr '\n' ' ' </tmp/f-$1.err | cut -c1-600)"
  echo "TARGET-DRIVESIM $1 $(tail -1 /tmp/ds-$1.err)"
  echo "TARGET-FAULT $1 exit=$code $(cat /tmp/f-$1.json)"
}
fault_run tpdo_once "--drop-tpdo 3,60,1"
fault_run tpdo_lost "--drop-tpdo 3,60,100000"
fault_run emcy "--emcy 5,60,0x2310"
fault_run heartbeat "--heartbeat-off 6,60"
# The link goes down after the 60th SYNC on the bus.
fault_run busoff "" \
  "candump -n 60 vcan0,080:7FF >/dev/null & echo \$! >/tmp/mw.pid; wait \$!; ip link set vcan0 down"
# The check of the checks: a product fault injected on purpose (the master sends joint 1's
# target 0.01 rad off at cycle 60, past its own checks, as a conversion bug would) must be
# found in what the drives followed, while the loop's own setpoints stay clean.
fault_run inject_jump "" "" "--set robot.canopen.fault_injection.setpoint_jump_cycle=60"
# 4. The trigger on gpio-sim: `linetrack trigger-test` with the libgpiod driver fires 200 pulses
#    on line 0 and reads strobe edges on line 1; the peer (sysfs only) watches line 0 and answers
#    each pulse with an edge 2 ms later, except pulses 10, 25 and 40. The host compares.
g=/sys/kernel/config/gpio-sim/lt
if mkdir $g $g/bank0 && echo 8 >$g/bank0/num_lines && echo 1 >$g/live; then
  chip=$(cat $g/bank0/chip_name)
  simdir=/sys/devices/platform/$(cat $g/dev_name)/$chip
  linetrack-gpio-peer $simdir 0 1 2000 7 10,25,40 >/tmp/peer.txt 2>/tmp/peer.err &
  peer=$!
  sleep 0.5
  linetrack trigger-test -c $cfg --set trigger.driver=gpiod --set trigger.chip=$chip \
    --set trigger.output_line=0 --set trigger.strobe_line=1 --set trigger.pulse_width_s=0.005 \
    --set trigger.strobe_window_s=0.010 --count 200 --json >/tmp/trigger.json 2>/tmp/trigger.err
  rc=$?
  wait $peer
  echo "TARGET-FILE trigger.err $(tr '\n' ' ' </tmp/trigger.err) $(tr '\n' ' ' </tmp/peer.err)"
  result trigger "$([ $rc = 0 ] && echo PASS || echo FAIL)" "trigger-test exit=$rc, chip $chip"
  # A bad line is refused by name, nothing started.
  linetrack trigger-test -c $cfg --set trigger.driver=gpiod --set trigger.chip=$chip \
    --set trigger.output_line=9 --count 1 >/dev/null 2>/tmp/trigger-bad.err
  echo "TARGET-FILE trigger-bad $? $(cat /tmp/trigger-bad.err)"
else
  result trigger FAIL "cannot create the gpio-sim chip"
fi

# 5. The triggered camera in the loop: `linetrack run` fires the GPIO trigger (libgpiod) on
#    gpio-sim line 0 every slot; the simulated cell's camera (the V4L2 output's thread) sees the
#    line's rising level through sysfs, exposes 2 ms later, answers with a strobe edge on line 1
#    (the loop's trigger reads it: the exposure stamp), embeds its own frame counter and exposure
#    stamp and writes the frame into the output node /dev/video1; it comes back on the capture
#    node /dev/video0 through vivid's loopback, and the loop ties it to its pulse by the camera's
#    stamp (PulseTiedCamera); the served frames' truth tag checks the tie. 640x480 (a DV timing
#    vivid offers; the focal length scaled so the look-ahead rows stay in the image). OSD text off
#    and video loopback on are the capture node's controls. The loop runs at 5 Hz (0.07 m/s: the
#    same 14 mm of path per step, feedforward off): under TCG a full frame takes ~100 ms to
#    render (3 ms on the host), which a 20 ms period cannot carry.
v4l2set="--set camera.driver=v4l2 --set sim.v4l2.serve=true --set camera.v4l2.device=/dev/video0
  --set sim.v4l2.device=/dev/video1 --set camera.v4l2.embedded_info=true
  --set camera.v4l2.set_exposure=false --set camera.v4l2.controls=0x00f0f001:2,0x00f0f025:1
  --set camera.width_px=640 --set camera.height_px=480 --set camera.focal_length_px=[800,800]
  --set camera.principal_point_px=[319.5,239.5] --set loop.period_s=0.2 --set cell.reference.speed_mps=0.07
  --set control.feedforward=false --set identify.max_frequency_hz=1
  --set camera.max_stamp_error_s=0.02"
trigset="--set camera.triggered=true --set trigger.driver=gpiod --set trigger.chip=$chip
  --set trigger.output_line=0 --set trigger.strobe_line=1 --set trigger.pulse_width_s=0.1
  --set trigger.strobe_window_s=0.15 --set sim.v4l2.gpio_sim_dir=$simdir
  --set sim.v4l2.trigger_line=0 --set sim.v4l2.strobe_line=1 --set sim.v4l2.strobe_delay_s=0.002"
if [ -n "$chip" ] && [ -e /dev/video0 ] && [ -e /dev/video1 ]; then
  # shellcheck disable=SC2086
  LD_PRELOAD=$probe LINETRACK_ALLOC_REPORT=/tmp/alloc-v4l2.txt \
    linetrack run --realtime --require-rt -c $cfg $v4l2set $trigset --json >/tmp/v4l2.json \
    2>/tmp/v4l2.err
  rc=$?
  echo "TARGET-FILE alloc-v4l2 $(cat /tmp/alloc-v4l2.txt 2>/dev/null)"
  echo "TARGET-FILE v4l2.json $(cat /tmp/v4l2.json)"
  echo "TARGET-FILE v4l2.err $(tr '\n' ' ' </tmp/v4l2.err | cut -c1-600)"
  result v4l2_loop "$([ $rc = 0 ] && echo PASS || echo FAIL)" "exit=$rc"
  # The check of the check: the camera's clock one period early (every frame's stamp names the
  # previous pulse, which no plausibility window can see) must show up in the truth tag.
  # shellcheck disable=SC2086
  linetrack run --realtime -c $cfg $v4l2set $trigset --set sim.v4l2.stamp_shift_slots=-1 \
    --duration 6 --json >/tmp/v4l2-shift.json 2>/tmp/v4l2-shift.err
  echo "TARGET-FILE v4l2-shift.json $(cat /tmp/v4l2-shift.json)"
  # Untriggered: the camera exposes on its own timer at the loop's grid and the driver ties
  # each frame to the grid instant its stamp names (camera.max_stamp_error_s), short.
  # shellcheck disable=SC2086
  linetrack run --realtime -c $cfg $v4l2set --duration 8 --json >/tmp/v4l2-timer.json \
    2>/tmp/v4l2-timer.err
  echo "TARGET-FILE v4l2-timer.json $(cat /tmp/v4l2-timer.json)"
  # What the device cannot do is refused by name before anything streams.
  # shellcheck disable=SC2086
  linetrack run --realtime -c $cfg $v4l2set $trigset --set camera.width_px=700 --duration 1 \
    >/dev/null 2>/tmp/v4l2-bad.err
  echo "TARGET-FILE v4l2-bad-size $? $(cat /tmp/v4l2-bad.err)"
  # shellcheck disable=SC2086
  linetrack run --realtime -c $cfg $v4l2set $trigset --set camera.v4l2.device=/dev/video9 \
    --duration 1 >/dev/null 2>/tmp/v4l2-bad.err
  echo "TARGET-FILE v4l2-bad-device $? $(cat /tmp/v4l2-bad.err)"
  # shellcheck disable=SC2086
  linetrack run --realtime -c $cfg $v4l2set $trigset --set camera.v4l2.set_exposure=true \
    --duration 1 >/dev/null 2>/tmp/v4l2-bad.err
  echo "TARGET-FILE v4l2-bad-exposure $? $(cat /tmp/v4l2-bad.err)"
else
  result v4l2_loop FAIL "no gpio-sim chip, or vivid gave no /dev/video0 and /dev/video1: $(ls /dev/video* 2>&1)"
fi

# 6. trigger-test with the triggered camera: the GPIO trigger on gpio-sim line 0, the simulated
#    cell's camera (as in 5) exposing on each pulse and answering with a strobe edge on line 1,
#    except for the pulses of ticks 10, 25 and 40, which it misses (no strobe, no frame). The
#    host checks the pulses, strobes and frames against that schedule. Noise-free images here:
#    the emulated camera renders in the test's process, beside the trigger's threads (TCG); the
#    pulses are 100 ms wide so that the camera's thread, polling sysfs between renders, sees each.
if [ -n "$chip" ] && [ -e /dev/video0 ]; then
  # shellcheck disable=SC2086
  linetrack trigger-test -c $cfg $v4l2set $trigset --set sim.v4l2.skip_ticks=10,25,40 \
    --set sim.camera.noise_sigma=0 --count 60 --json \
    >/tmp/trigger-cam.json 2>/tmp/trigger-cam.err
  rc=$?
  echo "TARGET-FILE trigger-cam.err $(tr '\n' ' ' </tmp/trigger-cam.err | cut -c1-400)"
  result trigger_camera "$([ $rc = 0 ] && echo PASS || echo FAIL)" "trigger-test exit=$rc"
else
  result trigger_camera FAIL "no gpio-sim chip or no V4L2 device"
fi

# 7. The triggered GigE Vision camera in the loop: the same GPIO trigger on gpio-sim line 0; the
#    simulated cell served as Aravis' fake camera on loopback (in-process), its trigger input
#    wired to line 0 (TriggerSource Line1 in its GenICam, set by the loop's Aravis driver): each
#    rising level fires its internal trigger 2 ms later, it exposes, strobes on line 1 and sends
#    the frame over GVCP/GVSP; the loop ties it to its pulse by the camera's stamp and the truth
#    tag checks the tie. In a private network namespace with loopback alone (GigE Vision
#    discovery broadcasts on every interface: vcan0 is up here). 5 Hz as in 5. The emulated
#    camera's threads run at normal priority (on one CPU a real-time render would starve the
#    rest) and the arm stands still for 2 s at the start: under TCG the first frames of a cold
#    process take about a second.
gigeset="--set camera.driver=aravis --set sim.gige.serve=true --set camera.aravis.trigger=Line1
  --set camera.width_px=640 --set camera.height_px=480 --set camera.focal_length_px=[800,800]
  --set camera.principal_point_px=[319.5,239.5] --set loop.period_s=0.2 --set cell.reference.speed_mps=0.07
  --set control.feedforward=false --set identify.max_frequency_hz=1
  --set camera.max_stamp_error_s=0.02 --set camera.triggered=true --set trigger.driver=gpiod
  --set trigger.chip=$chip --set trigger.output_line=0 --set trigger.strobe_line=1
  --set trigger.pulse_width_s=0.1 --set trigger.strobe_window_s=0.15
  --set sim.gige.gpio_sim_dir=$simdir --set sim.gige.trigger_line=0 --set sim.gige.strobe_line=1
  --set sim.gige.priority=0 --set cell.reference.start_delay_s=2"
# One line: the options go into `sh -c`, where a newline would end the command.
# shellcheck disable=SC2086
gigeset=$(echo $gigeset)
if [ -n "$chip" ]; then
  LD_PRELOAD=$probe LINETRACK_ALLOC_REPORT=/tmp/alloc-gige.txt unshare -n sh -c \
    "ip link set lo up && exec linetrack run --realtime --require-rt -c $cfg $gigeset --json" \
    >/tmp/gige.json 2>/tmp/gige.err
  rc=$?
  echo "TARGET-FILE alloc-gige $(cat /tmp/alloc-gige.txt 2>/dev/null)"
  echo "TARGET-FILE gige.json $(cat /tmp/gige.json)"
  echo "TARGET-FILE gige.err $(tr '\n' ' ' </tmp/gige.err | cut -c1-600)"
  result gige_loop "$([ $rc = 0 ] && echo PASS || echo FAIL)" "exit=$rc"
  # The check of the check: every frame labelled one slot off its pulse must be reported.
  # shellcheck disable=SC2086
  unshare -n sh -c "ip link set lo up && exec linetrack run --realtime -c $cfg $gigeset \
    --set camera.fault_injection.pulse_slot_shift=1 --duration 8 --json" \
    >/tmp/gige-shift.json 2>/tmp/gige-shift.err
  echo "TARGET-FILE gige-shift.json $(cat /tmp/gige-shift.json)"
  # A sensor interval of 2 loop cycles (camera.every_cycles): the loop pulses every other slot,
  # vision and the upper level run on those cycles (look-ahead rows 2 steps apart, 3 of them).
  # shellcheck disable=SC2086
  unshare -n sh -c "ip link set lo up && exec linetrack run --realtime -c $cfg $gigeset \
    --set camera.every_cycles=2 --set vision.lookahead_steps=3 --set identify.future_taps=4 \
    --set adapt.rotation.min_equations=5 --duration 14 --json" \
    >/tmp/gige-n2.json 2>/tmp/gige-n2.err
  echo "TARGET-FILE gige-n2.json $(cat /tmp/gige-n2.json)"
  echo "TARGET-FILE gige-n2.err $(tr '\n' ' ' </tmp/gige-n2.err | cut -c1-400)"
else
  result gige_loop FAIL "no gpio-sim chip"
fi

log=$(ls /tmp/candump.log 2>/dev/null | head -1)
if [ -n "$log" ]; then
  # Too large for the serial console: a tar on the virtio disk the host reads back.
  if tar -cf /dev/vda -C /tmp candump.log canopen.json sim.json trigger.json peer.txt \
    trigger-cam.json && sync; then
    result capture PASS "$(wc -l </tmp/candump.log) frames"
  else
    result capture FAIL "cannot write the results disk /dev/vda"
  fi
else
  result capture FAIL "no candump log"
fi
