cmake_minimum_required(VERSION 3.25)
project(silotwin VERSION 0.1.0 LANGUAGES C CXX)  # C: FindHDF5 probes with a C compile

# ---- options ------------------------------------------------------------------------------------
# SILOTWIN_ARCH: the -march target. "native" (default) tunes for the machine that builds and runs,
# which is how the DEM is meant to be used (a binary built next to the data). Set it to a portable
# baseline such as "x86-64-v2" (or empty for the compiler's default) to build binaries that run on
# any x86-64 machine. We never use -ffast-math: the watchdogs rely on std::isfinite.
set(SILOTWIN_ARCH "native" CACHE STRING "-march value for Release builds (empty: compiler default)")
option(SILOTWIN_WERROR "Treat warnings as errors (CI turns it on)" OFF)
option(SILOTWIN_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SILOTWIN_MPI "Spread sweeps and calibrations over MPI ranks (Open MPI)" ON)
option(SILOTWIN_TESTS "Build the GoogleTest suite" ON)
option(SILOTWIN_BENCH "Build the benchmarks in bench/" ON)
option(SILOTWIN_FUZZ "Build the libFuzzer targets in tests/fuzz (clang only; see scripts/fuzz)" OFF)
# Unity build: each target's files compiled a batch at a time, so that the headers and the inline
# code every file repeats (CLI11's validators, GoogleTest, fmt's formatters) are compiled once per
# batch: a fresh build takes about half the CPU time. Turn it off while editing one file often.
option(SILOTWIN_UNITY "Unity build (files compiled in batches)" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_UNITY_BUILD ${SILOTWIN_UNITY})
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

include(cmake/SilotwinCompile.cmake)
include(cmake/SilotwinDependencies.cmake)

add_subdirectory(core)
foreach(module parallel dem twin vision calibration study)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
add_subdirectory(tools)

if(SILOTWIN_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SILOTWIN_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
# The benchmarks are built on request (`cmake --build build --target benches`, or one by name as
# bench/README.md shows), not by a plain build: the quick suite and the main job do not run them.
# `scripts/test --all` (CI) builds them, so they keep compiling.
if(SILOTWIN_BENCH AND benchmark_FOUND)
  add_subdirectory(bench EXCLUDE_FROM_ALL)
endif()
