# silotwin_core: what every module shares — errors, strict TOML reading, the experiment file, the
# time-series schema, curves along h, HDF5 and atomic file output, provenance and progress display.
execute_process(COMMAND git describe --always --dirty WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                OUTPUT_VARIABLE SILOTWIN_GIT_DESCRIBE OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT SILOTWIN_GIT_DESCRIBE)
  set(SILOTWIN_GIT_DESCRIBE "no git")
endif()
configure_file(src/version.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/version.cpp @ONLY)

add_library(silotwin_core
  src/atomic_file.cpp
  src/calibration_file.cpp
  src/curves.cpp
  src/experiment.cpp
  src/hdf5.cpp
  src/progress.cpp
  src/statistics.cpp
  src/timeseries.cpp
  src/toml_reader.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/version.cpp)
target_include_directories(silotwin_core PUBLIC include)
target_include_directories(silotwin_core SYSTEM PUBLIC ${HDF5_INCLUDE_DIRS})
target_link_libraries(silotwin_core
  PUBLIC silotwin_flags tomlplusplus::tomlplusplus fmt::fmt ${HDF5_C_LIBRARIES}
  PRIVATE spdlog::spdlog)
