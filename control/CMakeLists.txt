add_library(linetrack_control
  src/kinematics.cpp src/setpoint_limiter.cpp src/feedforward.cpp src/reference_path.cpp
  src/pose_history.cpp src/camera_module.cpp src/upper_level.cpp src/test_motion.cpp src/speed_plan.cpp src/frame_fit.cpp)
add_library(linetrack::control ALIAS linetrack_control)
target_include_directories(linetrack_control PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_control PUBLIC Eigen3::Eigen PRIVATE linetrack_warnings)
