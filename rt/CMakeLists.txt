# The RT primitives: lock-free, allocation-free containers (header-only). The loop, the drivers'
# own threads and the adaptation hand data over through them; nothing else comes with them.
add_library(linetrack_rt_primitives INTERFACE)
add_library(linetrack::rt_primitives ALIAS linetrack_rt_primitives)
target_include_directories(linetrack_rt_primitives INTERFACE
  ${CMAKE_CURRENT_SOURCE_DIR}/primitives/include)

# The loop: the cycle, the executive, telemetry. It sees the robot and the camera through the
# driver interfaces only (linetrack::driver_api), never a driver.
add_library(linetrack_rt src/cycle.cpp src/executive.cpp src/telemetry.cpp)
add_library(linetrack::rt ALIAS linetrack_rt)
target_include_directories(linetrack_rt PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_rt PUBLIC linetrack_driver_api linetrack_rt_primitives
  linetrack_vision linetrack_control Threads::Threads PRIVATE spdlog::spdlog linetrack_warnings)
