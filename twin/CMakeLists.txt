# silotwin_twin: the silo twin on top of the DEM engine — scene files, filling and discharge,
# observables, snapshots and the simulated run's time series.
add_library(silotwin_twin
  src/cost.cpp
  src/deposition.cpp
  src/discharge.cpp
  src/fill.cpp
  src/run_state.cpp
  src/scene.cpp
  src/series.cpp
  src/silo.cpp
  src/simulate.cpp
  src/snapshot.cpp
  src/state_io.cpp)
target_include_directories(silotwin_twin PUBLIC include)
target_link_libraries(silotwin_twin PUBLIC silotwin_core silotwin_dem PRIVATE fmt::fmt spdlog::spdlog)
