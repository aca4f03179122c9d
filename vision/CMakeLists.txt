add_library(linetrack_vision src/intrinsics.cpp src/line_extractor.cpp src/width_gate.cpp)
add_library(linetrack::vision ALIAS linetrack_vision)
target_include_directories(linetrack_vision PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(linetrack_vision PRIVATE linetrack_warnings)
