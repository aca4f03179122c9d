find_package(GTest REQUIRED)
include(GoogleTest)

function(linetrack_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE linetrack_app GTest::gtest GTest::gtest_main GTest::gmock
    linetrack_warnings)
  target_compile_definitions(${name} PRIVATE LINETRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    LINETRACK_BINARY="$<TARGET_FILE:linetrack>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

# The allocation probe (alloc_probe/alloc_probe.hpp): linked into tests as objects (its
# malloc & co. then interpose glibc's in that executable), and as a library to LD_PRELOAD into
# the real binaries (the realtime runs here, the CANopen and V4L2 runs in the target).
add_library(linetrack_alloc_probe OBJECT alloc_probe/alloc_probe.cpp)
target_include_directories(linetrack_alloc_probe PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/alloc_probe)
target_link_libraries(linetrack_alloc_probe PUBLIC ${CMAKE_DL_LIBS} PRIVATE linetrack_warnings)
add_library(linetrack_alloc_probe_preload SHARED alloc_probe/alloc_probe.cpp)
target_link_libraries(linetrack_alloc_probe_preload PRIVATE ${CMAKE_DL_LIBS} linetrack_warnings)

add_executable(linetrack_allocating_loop alloc_probe/allocating_loop.cpp)
target_link_libraries(linetrack_allocating_loop PRIVATE Threads::Threads)
set(probe_check "${CMAKE_CURRENT_SOURCE_DIR}/alloc_probe/check_loop_allocations.sh \
$<TARGET_FILE:linetrack_alloc_probe_preload>")
if(NOT CMAKE_CXX_FLAGS MATCHES "sanitize")
  # Preloading needs the process's own malloc: not under a sanitizer.
  add_test(NAME alloc_probe.negative_control COMMAND sh -c "${probe_check} \
--expect-allocations $<TARGET_FILE:linetrack_allocating_loop>")
  # The real binary: the simulated cell with recording and online adaptation, on the wall clock,
  # through a rolling shutter (each row's pose from the joint history, in the loop).
  add_test(NAME alloc_probe.run_sim COMMAND sh -c "${probe_check} $<TARGET_FILE:linetrack> run \
--realtime -c ${PROJECT_SOURCE_DIR}/config/sim-paper.yaml --adapt --duration 2 \
--set camera.line_time_s=2e-5 --record ${CMAKE_CURRENT_BINARY_DIR}/alloc_probe_run.mcap")
  # The rigid-body arm (MuJoCo, stepped in the loop thread by the simulated cell) with the
  # adaptive feedforward publishing new models that the loop takes and the recorder records,
  # under time scaling (the envelope's inverse kinematics and the plan, every cycle).
  # The adaptive feedforward's publications reach the loop (a model per joint: its windows fit
  # the 3 s run) ...
  add_test(NAME alloc_probe.run_mujoco COMMAND sh -c "${probe_check} $<TARGET_FILE:linetrack> run \
--realtime -c ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --duration 3 \
--set cell.reference.time_scaling=true --set cell.reference.speed_mps=1.2 \
--set sim.robot.model=mujoco --set adapt.feedforward.enabled=true \
--set control.feedforward_file=feedforward/sim-fast-mujoco-per-joint.yaml \
--set identify.future_taps=16 --set identify.cross_taps=0 \
--set adapt.feedforward.window_s=1.7 --set adapt.feedforward.holdout_fraction=0.5 \
--set adapt.feedforward.update_every_s=0.85 \
--record ${CMAKE_CURRENT_BINARY_DIR}/alloc_probe_mujoco.mcap")
  # ... and the shipped coupled model (control/feedforward.hpp) drives the loop.
  add_test(NAME alloc_probe.run_mujoco_coupled COMMAND sh -c "${probe_check} \
$<TARGET_FILE:linetrack> run --realtime -c ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --duration 3 \
--set cell.reference.time_scaling=true --set cell.reference.speed_mps=1.2 \
--record ${CMAKE_CURRENT_BINARY_DIR}/alloc_probe_mujoco_coupled.mcap")
  # The same over GigE Vision: the Aravis driver in the loop (namespace rule as below).
  add_test(NAME alloc_probe.run_aravis COMMAND unshare -n sh -c "ip link set lo up && exec \
    ${probe_check} $<TARGET_FILE:linetrack> run --realtime -c \
    ${PROJECT_SOURCE_DIR}/config/sim-paper.yaml --duration 2 --set camera.driver=aravis \
    --set sim.gige.serve=true")
  set_tests_properties(alloc_probe.run_aravis PROPERTIES RUN_SERIAL ON)
  # Over KUKA RSI against the controller simulator on 127.0.0.1 (the shipped file's port).
  add_test(NAME alloc_probe.run_rsi COMMAND sh -c "$<TARGET_FILE:linetrack-robotsim> -c     ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --priority 70 2>/dev/null & sim=$!;     ${probe_check} $<TARGET_FILE:linetrack> run --realtime -c     ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --duration 2 --set robot.interface=rsi; rc=$?;     kill $sim 2>/dev/null; exit $rc")
  set_tests_properties(alloc_probe.run_rsi PROPERTIES RUN_SERIAL ON)
  # identify and calibrate through RSI: their RT sessions (the trajectory, the test motion).
  foreach(cmd IN ITEMS "identify --set identify.duration_s=2 --out ${CMAKE_CURRENT_BINARY_DIR}/alloc_probe_ff.yaml"
                       "calibrate --out ${CMAKE_CURRENT_BINARY_DIR}/alloc_probe_cal.yaml")
    string(REGEX MATCH "^[a-z]+" name "${cmd}")
    add_test(NAME alloc_probe.${name}_rsi COMMAND sh -c "$<TARGET_FILE:linetrack-robotsim> -c       ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --priority 70 2>/dev/null & sim=$!;       ${probe_check} $<TARGET_FILE:linetrack> ${cmd} -c ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml       --set robot.interface=rsi; rc=$?; kill $sim 2>/dev/null; exit $rc")
    set_tests_properties(alloc_probe.${name}_rsi PROPERTIES RUN_SERIAL ON)
  endforeach()
  # experiment table1 through RSI: the test motion, every pass (with the online adaptation and
  # the figure's trace) and every move back, each a loop of its own. A shorter path and at most
  # two adaptation passes keep it short; the controller counts consecutive late replies (80 s of
  # this machine's late replies would stop a cumulative one).
  add_test(NAME alloc_probe.experiment_rsi COMMAND sh -c "$<TARGET_FILE:linetrack-robotsim> -c \
    ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --priority 70 --timeout-rule consecutive \
    2>/dev/null & sim=$!; ${probe_check} --many-loops $<TARGET_FILE:linetrack> experiment table1 \
    -c ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --set robot.interface=rsi \
    --set adapt.convergence.max_passes=2 --out ${CMAKE_CURRENT_BINARY_DIR}/alloc_probe_table1; \
    rc=$?; kill $sim 2>/dev/null; exit $rc")
  set_tests_properties(alloc_probe.experiment_rsi PROPERTIES RUN_SERIAL ON TIMEOUT 300)
endif()

linetrack_test(control_tests control/kinematics_test.cpp control/setpoint_limiter_test.cpp
  control/upper_level_test.cpp
  control/feedforward_test.cpp control/camera_module_test.cpp control/speed_plan_test.cpp
  control/frame_fit_test.cpp)
# FrameFit is private to control/ (its header beside its source).
target_include_directories(control_tests PRIVATE ${PROJECT_SOURCE_DIR}/control/src)
linetrack_test(vision_tests vision/line_extractor_test.cpp vision/lens_test.cpp
  vision/illumination_test.cpp vision/gap_test.cpp vision/surface_test.cpp
  vision/width_gate_test.cpp)
linetrack_test(drivers_tests drivers/sim_cell_test.cpp drivers/mcap_test.cpp drivers/canopen_test.cpp
  drivers/trigger_test.cpp drivers/rsi_test.cpp drivers/rsi_robot_test.cpp)
# The rigid-body arm (MuJoCo, Debian's libmujoco-dev): its model against the cell's kinematics.
find_package(mujoco REQUIRED CONFIG)
linetrack_test(mujoco_arm_tests drivers/mujoco_arm_test.cpp)
target_link_libraries(mujoco_arm_tests PRIVATE mujoco::mujoco linetrack_alloc_probe)
linetrack_test(rt_cycle_allocation_test rt/cycle_allocation_test.cpp rt/alloc_probe_test.cpp)
linetrack_test(rt_cycle_tests rt/cycle_silence_test.cpp rt/cycle_robot_clock_test.cpp)
target_link_libraries(rt_cycle_allocation_test PRIVATE linetrack_alloc_probe)
linetrack_test(firmware_tests firmware/config_test.cpp firmware/config_doc_test.cpp firmware/run_test.cpp
  firmware/summary_test.cpp firmware/progress_test.cpp firmware/time_scaling_test.cpp)
target_link_libraries(firmware_tests PRIVATE nlohmann_json::nlohmann_json)
add_dependencies(firmware_tests linetrack)
linetrack_test(rt_primitives_tests rt/spsc_ring_test.cpp rt/double_buffer_test.cpp rt/slot_ring_test.cpp
  rt/triple_buffer_test.cpp)
linetrack_test(adapt_tests adapt/estimators_test.cpp adapt/adaptation_thread_test.cpp adapt/table1_test.cpp
  adapt/feedforward_adaptation_test.cpp)
linetrack_test(rt_executive_tests rt/executive_test.cpp rt/telemetry_test.cpp)
linetrack_test(firmware_realtime_tests firmware/realtime_test.cpp)
target_link_libraries(firmware_realtime_tests PRIVATE nlohmann_json::nlohmann_json
  linetrack_alloc_probe)
add_dependencies(firmware_realtime_tests linetrack)
linetrack_test(firmware_recording_tests firmware/recording_test.cpp)
linetrack_test(firmware_recorder_tests firmware/recorder_thread_test.cpp)
linetrack_test(firmware_doctor_tests firmware/doctor_test.cpp)
linetrack_test(firmware_service_tests firmware/service_test.cpp)
linetrack_test(firmware_calibration_state_tests firmware/calibration_state_test.cpp)
target_link_libraries(firmware_recording_tests PRIVATE nlohmann_json::nlohmann_json)
add_dependencies(firmware_recording_tests linetrack)

# The emulated PREEMPT_RT target (QEMU): CANopen over vcan0 against the drive simulator, the
# capture decoded by tshark. Label `target`; scripts/test.sh runs it alone (TCG timing suffers
# from parallel load).
# The Aravis camera against Aravis' GigE Vision fake camera on loopback, in a private network
# namespace with loopback alone (discovery broadcasts on every interface); the binary refuses
# to run anywhere else.
add_executable(drivers_aravis_tests drivers/aravis_camera_test.cpp drivers/gige_sim_camera_test.cpp)
target_link_libraries(drivers_aravis_tests PRIVATE linetrack_app GTest::gtest GTest::gmock
  PkgConfig::ARAVIS linetrack_warnings)
target_compile_definitions(drivers_aravis_tests PRIVATE LINETRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME drivers.aravis_camera COMMAND unshare -n sh -c
  "ip link set lo up && exec $<TARGET_FILE:drivers_aravis_tests>")
# GLib and Aravis keep process-lifetime caches that LeakSanitizer would report as leaks.
set_tests_properties(drivers.aravis_camera PROPERTIES TIMEOUT 300
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")
# doctor asks a GigE camera on its interface only: the fake camera as a process, same namespace.
add_test(NAME firmware.doctor_gige COMMAND unshare -n ${CMAKE_CURRENT_SOURCE_DIR}/firmware/doctor_gige.sh
  $<TARGET_FILE:linetrack> ${PROJECT_SOURCE_DIR}/config/sim-paper.yaml)
set_tests_properties(firmware.doctor_gige PROPERTIES TIMEOUT 60
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")

# `linetrack run` closed over GigE Vision: the cell served as Aravis' fake camera (same namespace
# rule as above).
add_executable(firmware_aravis_loop_tests firmware/aravis_loop_test.cpp)
target_link_libraries(firmware_aravis_loop_tests PRIVATE linetrack_app GTest::gtest
  nlohmann_json::nlohmann_json linetrack_alloc_probe linetrack_warnings)
target_compile_definitions(firmware_aravis_loop_tests PRIVATE
  LINETRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}" LINETRACK_BINARY="$<TARGET_FILE:linetrack>")
add_dependencies(firmware_aravis_loop_tests linetrack)
add_test(NAME firmware.aravis_loop COMMAND unshare -n sh -c
  "ip link set lo up && exec $<TARGET_FILE:firmware_aravis_loop_tests>")
# On the wall clock with an emulated camera whose thread competes for the CPU: run alone, or a
# loaded machine delays the camera's exposures beyond a slot (the world, not the driver).
# Label wallclock: a 4 ms loop against a peer in real time (docs/rsi.md says why the sanitizer
# pass leaves these out).
set_tests_properties(firmware.aravis_loop PROPERTIES TIMEOUT 300 RUN_SERIAL ON LABELS wallclock
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")

# The live view (firmware/live_server.hpp) with Foxglove's own client (tests/firmware/live_node,
# npm ci by scripts/setup.sh): a realtime run watched and checked against its summary; bad
# clients beside a good one; a stalled client during a realtime run under the allocation probe.
set(live_node ${CMAKE_CURRENT_SOURCE_DIR}/firmware/live_node)
add_test(NAME firmware.live_view COMMAND node ${live_node}/check.mjs $<TARGET_FILE:linetrack> run
  --realtime --adapt -c ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml --duration 2
  --live 127.0.0.1:0 --live-wait --json)
# The virtual clock with the adaptation thread: the recorder drains the view's last cycles after
# the session (and its estimates' buffer) is gone (ASan judges it).
add_test(NAME firmware.live_view_virtual COMMAND node ${live_node}/check.mjs
  $<TARGET_FILE:linetrack> run --adapt -c ${PROJECT_SOURCE_DIR}/config/sim-paper.yaml
  --live 127.0.0.1:0 --live-wait --json)
add_test(NAME firmware.live_bad_clients COMMAND node ${live_node}/bad_clients.mjs
  $<TARGET_FILE:linetrack> ${PROJECT_SOURCE_DIR}/config/sim-paper.yaml)
set_tests_properties(firmware.live_view firmware.live_view_virtual firmware.live_bad_clients
  PROPERTIES TIMEOUT 180)
if(NOT CMAKE_CXX_FLAGS MATCHES "sanitize")  # the probe is preloaded: not under a sanitizer
  add_test(NAME firmware.live_stalled_client COMMAND node ${live_node}/stalled.mjs
    $<TARGET_FILE:linetrack_alloc_probe_preload> $<TARGET_FILE:linetrack>
    ${PROJECT_SOURCE_DIR}/config/sim-fast.yaml)
  set_tests_properties(firmware.live_stalled_client PROPERTIES TIMEOUT 180)
endif()

# The trigger test's peer on gpio-sim (sysfs only), run inside the target.
add_executable(linetrack-gpio-peer target/gpio_peer.cpp)
target_link_libraries(linetrack-gpio-peer PRIVATE linetrack_warnings)
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  add_test(NAME target.emulated_rt
    COMMAND ${PROJECT_SOURCE_DIR}/scripts/target.sh ${CMAKE_BINARY_DIR}/target-out)
  set_tests_properties(target.emulated_rt PROPERTIES LABELS target TIMEOUT 900 RUN_SERIAL ON)
endif()

# Benchmarks (not tests): built with the tests, run by scripts/bench.sh.
add_executable(bench_cycle bench/bench_cycle.cpp)
target_link_libraries(bench_cycle PRIVATE linetrack_app linetrack_warnings)
add_executable(bench_latency bench/bench_latency.cpp)
target_link_libraries(bench_latency PRIVATE linetrack_rt linetrack_warnings)
# In a block of its own: ViSP's package config sets variables (CMAKE_CXX_STANDARD 17, -fopenmp
# in the flags) that would otherwise apply to every target defined after it in this directory
# (seen: the RSI loop tests compiled as C++17 once scripts/setup-bench.sh had installed ViSP).
block(SCOPE_FOR VARIABLES)
find_package(OpenCV QUIET COMPONENTS core imgproc)
if(OpenCV_FOUND)
  add_executable(bench_extraction bench/bench_extraction.cpp)
  target_link_libraries(bench_extraction PRIVATE linetrack_drivers ${OpenCV_LIBS})
  target_include_directories(bench_extraction SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  find_package(VISP QUIET COMPONENTS visp_core visp_me HINTS /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/visp)
  message(STATUS "ViSP for the extraction benchmark: ${VISP_FOUND}")
  if(VISP_FOUND)
    # ViSP 3.5's headers are not valid C++20: its part is a C++17 library behind a plain API.
    add_library(bench_visp_peer STATIC bench/visp_peer.cpp)
    set_target_properties(bench_visp_peer PROPERTIES CXX_STANDARD 17)
    target_link_libraries(bench_visp_peer PRIVATE ${VISP_LIBRARIES})
    target_include_directories(bench_visp_peer SYSTEM PRIVATE ${VISP_INCLUDE_DIRS})
    target_compile_definitions(bench_extraction PRIVATE LINETRACK_WITH_VISP)
    target_link_libraries(bench_extraction PRIVATE bench_visp_peer ${VISP_LIBRARIES})
  endif()
endif()
endblock()

# `run --realtime` over KUKA RSI against linetrack-robotsim on 127.0.0.1 (two processes).
# On the wall clock like the GigE loop: alone, so that the parallel tests' load does not decide
# whether the controller sees a reply late (the counts asserted do not depend on it anyway).
add_executable(firmware_rsi_loop_tests firmware/rsi_loop_test.cpp)
target_link_libraries(firmware_rsi_loop_tests PRIVATE linetrack_app GTest::gtest GTest::gtest_main
  nlohmann_json::nlohmann_json linetrack_warnings)
target_compile_definitions(firmware_rsi_loop_tests PRIVATE
  LINETRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}" LINETRACK_BINARY="$<TARGET_FILE:linetrack>")
gtest_discover_tests(firmware_rsi_loop_tests DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 300 RUN_SERIAL ON LABELS wallclock)
target_compile_definitions(firmware_rsi_loop_tests PRIVATE
  LINETRACK_ROBOTSIM="$<TARGET_FILE:linetrack-robotsim>")
add_dependencies(firmware_rsi_loop_tests linetrack linetrack-robotsim)

# The emulated cabinet PC (scripts/cabinet.sh): a Debian bookworm root file system (mmdebstrap)
# booted with systemd under the PREEMPT_RT kernel in QEMU; the packages of build/package installed
# with dpkg, the service exercised (user, capabilities, SCHED_FIFO and mlock seen from /proc, the
# controlled stop, CANopen against linetrack-drivesim@, the watchdog on a stalled loop), purged.
# Label `deploy`; alone (TCG timing suffers from parallel load). Needs the packages
# (scripts/package.sh --no-build) and, for a first root file system, Debian's mirror.
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  add_test(NAME deploy.cabinet
    COMMAND ${PROJECT_SOURCE_DIR}/scripts/cabinet.sh ${CMAKE_BINARY_DIR}/cabinet-out)
  set_tests_properties(deploy.cabinet PROPERTIES LABELS deploy TIMEOUT 1800 RUN_SERIAL ON)
endif()
