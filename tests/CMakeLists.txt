find_package(GTest REQUIRED)
include(GoogleTest)

function(linetrack_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE linetrack_app GTest::gtest GTest::gtest_main GTest::gmock
    linetrack_warnings)
  target_compile_definitions(${name} PRIVATE LINETRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    LINETRACK_BINARY="$<TARGET_FILE:linetrack>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()
