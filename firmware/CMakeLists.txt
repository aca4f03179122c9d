

# The application library: configuration, the simulated job, identification. The executable
# and the tests link it.
add_library(linetrack_app src/config_reader.cpp src/app_config.cpp src/sim_job.cpp
  src/sim_session.cpp src/experiment.cpp)
add_library(linetrack::app ALIAS linetrack_app)
target_include_directories(linetrack_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_app PUBLIC linetrack_rt linetrack_adapt linetrack_drivers yaml-cpp
  PRIVATE nlohmann_json::nlohmann_json linetrack_warnings)

add_executable(linetrack src/main.cpp)
target_link_libraries(linetrack PRIVATE linetrack_app CLI11::CLI11 linetrack_warnings)
