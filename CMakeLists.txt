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

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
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
if(SILOTWIN_BENCH AND benchmark_FOUND)
  add_subdirectory(bench)
endif()
