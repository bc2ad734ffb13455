# silotwin_twin: the silo twin on top of the DEM engine — scene files, filling and discharge,
# observables, snapshots and the simulated run's time series.
add_library(silotwin_twin
  src/scene.cpp
  src/series.cpp
  src/snapshot.cpp)
target_include_directories(silotwin_twin PUBLIC include)
target_link_libraries(silotwin_twin PUBLIC silotwin_core PRIVATE fmt::fmt spdlog::spdlog)
