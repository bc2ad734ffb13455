# silotwin_core: what every module shares — errors, strict TOML reading, the experiment file, the
# time-series schema, curves along h, HDF5 and atomic file output, provenance and progress display.
# The version source names the commit: written at every build (cmake/SilotwinVersion.cmake).
set(SILOTWIN_VERSION_ARGS
    -DIN=${CMAKE_CURRENT_SOURCE_DIR}/src/version.cpp.in -DOUT=${CMAKE_CURRENT_BINARY_DIR}/version.cpp
    -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DPROJECT_VERSION=${PROJECT_VERSION}
    -DCMAKE_BUILD_TYPE=${CMAKE_BUILD_TYPE} -DSILOTWIN_ARCH=${SILOTWIN_ARCH})
execute_process(COMMAND ${CMAKE_COMMAND} ${SILOTWIN_VERSION_ARGS}
                -P ${PROJECT_SOURCE_DIR}/cmake/SilotwinVersion.cmake)
add_custom_target(silotwin_version
  COMMAND ${CMAKE_COMMAND} ${SILOTWIN_VERSION_ARGS} -P ${PROJECT_SOURCE_DIR}/cmake/SilotwinVersion.cmake
  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/version.cpp VERBATIM)
# Alone, so that a new commit recompiles this file only, not a unity batch.
set_source_files_properties(${CMAKE_CURRENT_BINARY_DIR}/version.cpp
                            PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)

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
add_dependencies(silotwin_core silotwin_version)
target_include_directories(silotwin_core PUBLIC include)
target_include_directories(silotwin_core SYSTEM PUBLIC ${HDF5_INCLUDE_DIRS})
target_link_libraries(silotwin_core
  PUBLIC silotwin_flags tomlplusplus::tomlplusplus fmt::fmt ${HDF5_C_LIBRARIES}
  PRIVATE spdlog::spdlog)
