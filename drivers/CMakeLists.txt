# Drivers, one library per concern, each with include/linetrack/drivers/... + src/:
#   api/         the interfaces the loop talks to (robot, camera, clock): all the loop sees
#   sim/         the simulated world: line, arm dynamics, renderer, the cell (no hardware)
#   camera/      real cameras: Aravis (GigE Vision), V4L2, embedded image information, truth tag
#   camera_sim/  the simulated cell served through the real camera stacks (Aravis fake
#                camera, a V4L2 output device)
#   canopen/     SocketCAN and the CiA 402 master
#   canopen_sim/ the CiA 402 drive simulator (the simulated arm behind six drives)
#   trigger/     the camera trigger: GPIO (libgpiod), simulated, edge association, pulse tie
#   recording/   the MCAP format (writer, streaming reader, CDR), recording taps, replay drivers
#   rsi/         KUKA RSI: the controller's ethernet configuration, robot packets, replies,
#                the driver (UDP, the robot as the loop's clock)
#   rsi_sim/     the robot controller simulator behind RSI (the simulated arm, fault injection)
# linetrack::drivers is all of them, for the application and the tests.
find_package(PkgConfig REQUIRED)

add_library(linetrack_driver_api api/src/clock.cpp)
add_library(linetrack::driver_api ALIAS linetrack_driver_api)
target_include_directories(linetrack_driver_api PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/api/include)
target_link_libraries(linetrack_driver_api PRIVATE linetrack_warnings)

# The simulated arm reuses the controller's kinematics code (with the true mount and plane) and
# the pinhole intrinsics type.
find_package(mujoco REQUIRED CONFIG)  # libmujoco-dev: the rigid-body arm
find_package(pugixml REQUIRED)  # the arm's MJCF given elastic joints; the RSI configuration
add_library(linetrack_sim sim/src/line_curve.cpp sim/src/joint_dynamics.cpp
  sim/src/line_renderer.cpp sim/src/surface.cpp sim/src/arm_dynamics.cpp sim/src/mujoco_arm.cpp sim/src/sim_cell.cpp)
add_library(linetrack::sim ALIAS linetrack_sim)
target_include_directories(linetrack_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/sim/include)
target_link_libraries(linetrack_sim PUBLIC linetrack_driver_api linetrack_control linetrack_vision
  linetrack_trigger PRIVATE linetrack_rt_primitives linetrack_warnings mujoco::mujoco
  pugixml::pugixml)

# GigE Vision / USB3 Vision cameras: Aravis 0.8 (its .pc needs libusb-1.0's, installed by setup).
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET GLOBAL aravis-0.8)
add_library(linetrack_cameras camera/src/aravis_camera.cpp camera/src/gige_open.cpp camera/src/v4l2_camera.cpp
  camera/src/v4l2_util.cpp camera/src/frame_tag.cpp camera/src/embedded_info.cpp)
add_library(linetrack::cameras ALIAS linetrack_cameras)
target_include_directories(linetrack_cameras PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/camera/include)
target_link_libraries(linetrack_cameras PUBLIC linetrack_driver_api
  PRIVATE linetrack_rt_primitives PkgConfig::ARAVIS Threads::Threads linetrack_warnings)

add_library(linetrack_camera_sim camera_sim/src/frame_renderer.cpp
  camera_sim/src/gige_sim_camera.cpp camera_sim/src/gpio_sim_pins.cpp
  camera_sim/src/v4l2_sim_output.cpp)
add_library(linetrack::camera_sim ALIAS linetrack_camera_sim)
target_include_directories(linetrack_camera_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/camera_sim/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/camera/src)  # v4l2_util.hpp, the cameras' private helper
target_link_libraries(linetrack_camera_sim PUBLIC linetrack_sim linetrack_cameras
  PRIVATE PkgConfig::ARAVIS Threads::Threads linetrack_warnings)

add_library(linetrack_canopen canopen/src/socketcan_bus.cpp canopen/src/canopen.cpp
  canopen/src/cia402_master.cpp)
add_library(linetrack::canopen ALIAS linetrack_canopen)
target_include_directories(linetrack_canopen PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/canopen/include)
target_link_libraries(linetrack_canopen PUBLIC linetrack_driver_api PRIVATE linetrack_warnings)

add_library(linetrack_canopen_sim canopen_sim/src/drive_sim.cpp)
add_library(linetrack::canopen_sim ALIAS linetrack_canopen_sim)
target_include_directories(linetrack_canopen_sim PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/canopen_sim/include)
target_link_libraries(linetrack_canopen_sim PUBLIC linetrack_canopen linetrack_sim
  PRIVATE linetrack_warnings)

# GPIO trigger: libgpiod 1.6 (the v1 API), linked statically so the target's initramfs needs no
# extra library.
pkg_check_modules(GPIOD REQUIRED libgpiod>=1.6)
add_library(linetrack_trigger trigger/src/edge_associator.cpp trigger/src/sim_trigger.cpp
  trigger/src/pulse_tie.cpp
  trigger/src/gpiod_trigger.cpp)
add_library(linetrack::trigger ALIAS linetrack_trigger)
target_include_directories(linetrack_trigger PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/trigger/include
  PRIVATE ${GPIOD_INCLUDE_DIRS})
target_link_libraries(linetrack_trigger PUBLIC linetrack_driver_api
  PRIVATE linetrack_rt_primitives -l:libgpiod.a Threads::Threads linetrack_warnings)

# MCAP recordings: zstd chunks (libzstd), CRC-32 from libdeflate.
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(DEFLATE REQUIRED IMPORTED_TARGET libdeflate)
add_library(linetrack_recording_io recording/src/mcap_writer.cpp recording/src/mcap_reader.cpp
  recording/src/tap.cpp recording/src/replay.cpp)
add_library(linetrack::recording_io ALIAS linetrack_recording_io)
target_include_directories(linetrack_recording_io PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/recording/include)
target_link_libraries(linetrack_recording_io PUBLIC linetrack_driver_api
  PRIVATE PkgConfig::ZSTD PkgConfig::DEFLATE linetrack_warnings)

# KUKA RSI: the ethernet configuration file is read with pugixml (Debian's libpugixml-dev).
add_library(linetrack_rsi rsi/src/ethernet_config.cpp rsi/src/packet.cpp
  rsi/src/ipoc_clock.cpp rsi/src/rsi_robot.cpp)
add_library(linetrack::rsi ALIAS linetrack_rsi)
target_include_directories(linetrack_rsi PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/rsi/include)
target_link_libraries(linetrack_rsi PUBLIC linetrack_driver_api linetrack_rt_primitives PRIVATE pugixml::pugixml
  linetrack_warnings)

add_library(linetrack_rsi_sim rsi_sim/src/controller_sim.cpp)
add_library(linetrack::rsi_sim ALIAS linetrack_rsi_sim)
target_include_directories(linetrack_rsi_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/rsi_sim/include)
target_link_libraries(linetrack_rsi_sim PUBLIC linetrack_rsi linetrack_sim PRIVATE pugixml::pugixml
  linetrack_warnings)

add_library(linetrack_drivers INTERFACE)
add_library(linetrack::drivers ALIAS linetrack_drivers)
target_link_libraries(linetrack_drivers INTERFACE linetrack_driver_api linetrack_sim
  linetrack_cameras linetrack_camera_sim linetrack_canopen linetrack_canopen_sim
  linetrack_trigger linetrack_recording_io linetrack_rsi linetrack_rsi_sim)
