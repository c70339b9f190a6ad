cmake_minimum_required(VERSION 3.25)
project(nanomrac VERSION 0.1.0 LANGUAGES CXX)

# nanomrac: indirect MRAC of a piezo nanopositioner (Eielsen & Gravdahl), as a set of
# services. See README.md for the quick start and docs/ for the design notes.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

option(NANOMRAC_BUILD_TESTS "Build the GoogleTest suite" ON)
option(NANOMRAC_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)

# Pure math needs Eigen only; the rest of the stack is found here once so that every
# later target (services, gateway, recorder) only adds code.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(fastcdr REQUIRED)
find_package(fastrtps REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_program(FASTDDSGEN fastddsgen REQUIRED)

add_compile_options(-Wall -Wextra -Wpedantic)
# GCC 12 reports false positives inside Eigen's fixed-size kernels once inlined.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_compile_options(-Wno-maybe-uninitialized -Wno-array-bounds)
endif()

add_subdirectory(idl)
add_subdirectory(common)
add_subdirectory(clients)
add_subdirectory(services)

if(NANOMRAC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
