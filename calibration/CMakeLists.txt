# silotwin_calibration: the fitted laws (Beverloo, dissipation master curve) and the DEM calibration
# driven by Ceres over a ReplayModel.
add_library(silotwin_calibration
  src/ceres_search.cpp
  src/curve_modes.cpp
  src/curve_residuals.cpp
  src/dem_calibration.cpp
  src/evaluation_cache.cpp
  src/evaluator.cpp
  src/fitted_laws.cpp
  src/flow_window.cpp
  src/parameter_errors.cpp
  src/parameters.cpp
  src/replay_jobs.cpp
  src/response_surface.cpp)
target_include_directories(silotwin_calibration PUBLIC include)
target_link_libraries(silotwin_calibration
  PUBLIC silotwin_core silotwin_parallel silotwin_flags
  PRIVATE Ceres::ceres Eigen3::Eigen fmt::fmt spdlog::spdlog nlohmann_json::nlohmann_json Threads::Threads)
# GCC 12 reports a false -Wmaybe-uninitialized inside its own AVX-512 intrinsics when Eigen's
# small dense eigen-solver is inlined with -march=native; it is not in our code.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set_source_files_properties(src/dem_calibration.cpp src/parameter_errors.cpp
                              src/response_surface.cpp src/ceres_search.cpp src/curve_modes.cpp
                              PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized")
endif()

# The ReplayModel over the real silo twin, kept apart so that the calibration itself does not
# depend on the DEM.
if(TARGET silotwin_twin)
  add_library(silotwin_calibration_twin src/twin_replay.cpp)
  target_link_libraries(silotwin_calibration_twin
    PUBLIC silotwin_calibration silotwin_twin silotwin_core silotwin_flags
    PRIVATE fmt::fmt tomlplusplus::tomlplusplus)
endif()
