# Adaptation of the calibration (paper sec. 2.1, 2.2): estimators and the adaptation beside the
# loop. It reads the loop's cycle records and publishes control::CalibrationParams.
add_library(linetrack_adapt src/time_scale_estimator.cpp src/rotation_estimator.cpp
  src/adaptation.cpp src/adaptation_thread.cpp src/feedforward_adaptation.cpp)
add_library(linetrack::adapt ALIAS linetrack_adapt)
target_include_directories(linetrack_adapt PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_adapt PUBLIC linetrack_rt linetrack_control Threads::Threads PRIVATE linetrack_warnings)
