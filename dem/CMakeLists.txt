# silotwin_dem: the generic DEM engine (particles, contact law, walls, bodies, neighbour lists,
# integrator, watchdogs). The silo twin (twin/) builds on it.
add_library(silotwin_dem
  src/engine.cpp
  src/engine_state.cpp
  src/forces.cpp
  src/integrator.cpp
  src/neighbour_list.cpp
  src/material.cpp
  src/packing.cpp
  src/thread_team.cpp)
target_include_directories(silotwin_dem PUBLIC include)
target_link_libraries(silotwin_dem PUBLIC silotwin_core silotwin_flags PRIVATE fmt::fmt)
# Threads: the engine's own team (src/thread_team.hpp says why not OpenMP).
target_link_libraries(silotwin_dem PRIVATE Threads::Threads)
# The contact law runs as a loop GCC vectorises (forces.cpp). sqrt vectorises only without errno,
# and the law's selects (Coulomb clamp, ended contacts) are if-converted only when the compiler
# may evaluate both sides, i.e. without trapping math: the engine reads neither errno nor the
# floating-point exception flags (its watchdogs test std::isfinite), so neither changes a result.
target_compile_options(silotwin_dem PRIVATE -fno-math-errno -fno-trapping-math)
