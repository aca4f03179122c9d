cmake_minimum_required(VERSION 3.25)
project(linetrack VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(LINETRACK_WERROR "Treat warnings as errors" ON)
option(LINETRACK_BUILD_TESTS "Build the unit tests" ON)
option(LINETRACK_FUZZ "Build the libFuzzer targets (clang; the fuzz preset)" OFF)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)

# Immediate binding and full RELRO: no lazy PLT resolution (the dynamic linker's lock) the first
# time the loop calls a library function, and what lintian's hardening checks ask of a package.
# Fortified libc calls in optimized builds.
add_link_options(-Wl,-z,relro,-z,now)
add_compile_definitions($<$<CONFIG:Release>:_FORTIFY_SOURCE=2>)

add_library(linetrack_warnings INTERFACE)
target_compile_options(linetrack_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
  -Wno-sign-conversion $<$<BOOL:${LINETRACK_WERROR}>:-Werror>)

# Module libraries. Library dependencies follow the data flow: the loop (rt) composes vision and
# control and sees the drivers through their interfaces (linetrack::driver_api) only; control and
# vision know nothing of drivers; adapt sits beside the loop.
add_subdirectory(control)
add_subdirectory(vision)
add_subdirectory(rt)
add_subdirectory(drivers)
add_subdirectory(adapt)
add_subdirectory(firmware)

if(LINETRACK_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(LINETRACK_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
include(firmware/deploy/packaging.cmake)
