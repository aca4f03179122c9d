

# The application library: configuration, the simulated job, identification. The executable
# and the tests link it.
add_library(linetrack_app src/config_reader.cpp src/app_config.cpp src/app_schema.cpp src/app_consistency.cpp src/sim_job.cpp src/feedforward_refit.cpp
  src/sim_session.cpp src/experiment.cpp src/table1_runner.cpp src/recording.cpp src/recording_format.cpp
  src/recording_reader.cpp src/replay.cpp src/trigger_test.cpp src/progress.cpp
  src/camera_rig.cpp src/rsi_summary.cpp src/robot_link.cpp src/trajectory_session.cpp
  src/calibrate_realtime.cpp src/doctor.cpp src/doctor_devices.cpp src/service.cpp src/calibration_state.cpp
  src/state_commands.cpp src/tool_commands.cpp)
add_library(linetrack::app ALIAS linetrack_app)
# The version recorded in every recording: the project version and the commit it was built from.
execute_process(COMMAND git describe --always --dirty --abbrev=12
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} OUTPUT_VARIABLE LINETRACK_GIT
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
set_source_files_properties(src/recording.cpp PROPERTIES COMPILE_DEFINITIONS
  "LINETRACK_VERSION=\"${PROJECT_VERSION}+${LINETRACK_GIT}\"")
# sd_notify(3): READY, STATUS, STOPPING and the watchdog under systemd (service.hpp).
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
# doctor reads a CAN interface's bit rate over netlink (libnl-route-3; docs/dependencies.md).
pkg_check_modules(NLROUTE REQUIRED IMPORTED_TARGET libnl-route-3.0)
target_include_directories(linetrack_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The live view's server (live_server.hpp): Debian's websocketpp 0.8.2 over standalone asio.
# websocketpp 0.8.2 does not compile as C++20 (constructors spelled with template-ids), so the
# server is a C++17 library whose header includes nothing of the project.
find_path(WEBSOCKETPP_INCLUDE websocketpp/server.hpp REQUIRED)
find_path(ASIO_INCLUDE asio.hpp REQUIRED)
add_library(linetrack_live STATIC src/live_server.cpp)
set_target_properties(linetrack_live PROPERTIES CXX_STANDARD 17)
target_include_directories(linetrack_live PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(linetrack_live SYSTEM PRIVATE ${WEBSOCKETPP_INCLUDE} ${ASIO_INCLUDE})
target_compile_definitions(linetrack_live PRIVATE ASIO_STANDALONE)
# Under ThreadSanitizer GCC warns that asio's atomic_thread_fence is not instrumented (-Wtsan);
# the TSan tests do not run the server. Only there: clang (clang-tidy) knows no -Wno-tsan.
if(CMAKE_CXX_FLAGS MATCHES "sanitize=thread" AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(linetrack_live PRIVATE -Wno-tsan)
endif()
target_link_libraries(linetrack_live PRIVATE nlohmann_json::nlohmann_json Threads::Threads
  linetrack_warnings)
target_link_libraries(linetrack_app PUBLIC linetrack_rt linetrack_adapt linetrack_drivers yaml-cpp
  linetrack_live PRIVATE nlohmann_json::nlohmann_json PkgConfig::SYSTEMD PkgConfig::NLROUTE linetrack_warnings)

# `--version` of the executables (and the man pages made from it).
set(LINETRACK_VERSION_TEXT "${PROJECT_VERSION}+${LINETRACK_GIT}")
add_executable(linetrack src/main.cpp)
target_compile_definitions(linetrack PRIVATE LINETRACK_VERSION_TEXT="${LINETRACK_VERSION_TEXT}")
target_link_libraries(linetrack PRIVATE linetrack_app CLI11::CLI11 nlohmann_json::nlohmann_json
  linetrack_warnings)

# The drive simulator: six CiA 402 drives on a SocketCAN interface (tests, the emulated target).
add_executable(linetrack-drivesim src/drivesim_main.cpp)
target_compile_definitions(linetrack-drivesim PRIVATE LINETRACK_VERSION_TEXT="${LINETRACK_VERSION_TEXT}")
target_link_libraries(linetrack-drivesim PRIVATE linetrack_app CLI11::CLI11 linetrack_warnings)

# The robot controller simulator: KUKA RSI on loopback, the simulated arm behind it (tests, a
# desk without a robot).
add_executable(linetrack-robotsim src/robotsim_main.cpp)
target_compile_definitions(linetrack-robotsim PRIVATE LINETRACK_VERSION_TEXT="${LINETRACK_VERSION_TEXT}")
target_link_libraries(linetrack-robotsim PRIVATE linetrack_app CLI11::CLI11 linetrack_warnings)

# The shipped executables without the compilers' .comment notes (the C runtime's objects carry
# them too; lintian's binary-has-unneeded-section).
foreach(exe IN ITEMS linetrack linetrack-drivesim linetrack-robotsim)
  add_custom_command(TARGET ${exe} POST_BUILD
    COMMAND ${CMAKE_OBJCOPY} --remove-section=.comment $<TARGET_FILE:${exe}> VERBATIM)
endforeach()
