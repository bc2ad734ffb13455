# silotwin_twin: the silo twin on top of the DEM engine — scene files, filling and discharge,
# observables, snapshots and the simulated run's time series.
add_library(silotwin_twin
  src/scene.cpp
  src/deposition.cpp
  src/series.cpp
  src/simulate.cpp
  src/snapshot.cpp
  src/state_io.cpp)
target_include_directories(silotwin_twin PUBLIC include)
target_link_libraries(silotwin_twin PUBLIC silotwin_core silotwin_dem PRIVATE fmt::fmt spdlog::spdlog)
