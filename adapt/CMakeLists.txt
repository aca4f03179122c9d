# Adaptation of the calibration (paper sec. 2.1, 2.2) is the next issue. The cycle already reads a
# control::CalibrationParams each step; this library will publish them.
add_library(linetrack_adapt INTERFACE)
add_library(linetrack::adapt ALIAS linetrack_adapt)
target_include_directories(linetrack_adapt INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_adapt INTERFACE linetrack_control)
