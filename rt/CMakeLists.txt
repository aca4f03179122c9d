add_library(linetrack_rt src/cycle.cpp src/executive.cpp src/telemetry.cpp)
add_library(linetrack::rt ALIAS linetrack_rt)
target_include_directories(linetrack_rt PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_rt PUBLIC linetrack_drivers linetrack_vision linetrack_control
  Threads::Threads PRIVATE spdlog::spdlog linetrack_warnings)
