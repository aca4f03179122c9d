# Driver interfaces and their implementations: today the simulated cell; hardware (CiA 402 over
# SocketCAN, Aravis, V4L2, libgpiod) and replay drivers come next behind the same interfaces.
add_library(linetrack_drivers
  src/sim/line_curve.cpp src/sim/joint_dynamics.cpp src/sim/line_renderer.cpp src/sim/sim_cell.cpp
  src/mcap/mcap_writer.cpp src/mcap/mcap_reader.cpp src/tap.cpp src/replay.cpp
  src/can/socketcan_bus.cpp src/canopen/canopen.cpp src/canopen/cia402_master.cpp
  src/canopen/drive_sim.cpp src/clock.cpp src/trigger/edge_associator.cpp
  src/trigger/sim_trigger.cpp src/trigger/gpiod_trigger.cpp src/camera/aravis_camera.cpp
  src/sim/frame_renderer.cpp src/sim/gige_sim_camera.cpp src/camera/frame_tag.cpp
  src/camera/v4l2_camera.cpp src/camera/v4l2_util.cpp src/sim/v4l2_sim_output.cpp)
add_library(linetrack::drivers ALIAS linetrack_drivers)
target_include_directories(linetrack_drivers PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The simulated arm reuses the controller's kinematics code (with the true mount and plane) and
# the pinhole intrinsics type; the interfaces themselves depend on nothing.
target_link_libraries(linetrack_drivers PUBLIC linetrack_control linetrack_vision PRIVATE linetrack_warnings)

# MCAP recordings: zstd chunks (libzstd), CRC-32 from libdeflate.
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(DEFLATE REQUIRED IMPORTED_TARGET libdeflate)
target_link_libraries(linetrack_drivers PRIVATE PkgConfig::ZSTD PkgConfig::DEFLATE)

# GPIO trigger: libgpiod 1.6 (the v1 API), linked statically so the target's initramfs needs no
# extra library. The trigger's threads hand records to the loop through the RT primitives'
# SpscRing (header-only; drivers do not link the loop).
pkg_check_modules(GPIOD REQUIRED libgpiod>=1.6)
target_include_directories(linetrack_drivers PRIVATE ${GPIOD_INCLUDE_DIRS}
  ${CMAKE_SOURCE_DIR}/rt/include)
target_link_libraries(linetrack_drivers PRIVATE -l:libgpiod.a Threads::Threads)

# GigE Vision / USB3 Vision cameras: Aravis 0.8 (its .pc needs libusb-1.0's, installed by setup).
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET GLOBAL aravis-0.8)
target_link_libraries(linetrack_drivers PRIVATE PkgConfig::ARAVIS)
