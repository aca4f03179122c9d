# libFuzzer (clang-14, Debian's libfuzzer-14-dev): configure with the `fuzz` preset.
add_executable(mcap_reader_fuzzer mcap_reader_fuzzer.cpp)
target_link_libraries(mcap_reader_fuzzer PRIVATE linetrack_app)
target_link_options(mcap_reader_fuzzer PRIVATE -fsanitize=fuzzer)

add_executable(rsi_packet_fuzzer rsi_packet_fuzzer.cpp)
target_link_libraries(rsi_packet_fuzzer PRIVATE linetrack_rsi)
target_compile_definitions(rsi_packet_fuzzer PRIVATE LINETRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_options(rsi_packet_fuzzer PRIVATE -fsanitize=fuzzer)
