# silotwin_calibration: the fitted laws (Beverloo, dissipation master curve) and the DEM calibration
# driven by Ceres over a ReplayModel.
add_library(silotwin_calibration
  src/fitted_laws.cpp
  src/flow_window.cpp)
target_include_directories(silotwin_calibration PUBLIC include)
target_link_libraries(silotwin_calibration
  PUBLIC silotwin_core silotwin_flags
  PRIVATE Ceres::ceres Eigen3::Eigen fmt::fmt spdlog::spdlog nlohmann_json::nlohmann_json Threads::Threads)
