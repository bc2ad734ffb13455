# silotwin_dem: the generic DEM engine (particles, contact law, walls, bodies, neighbour lists,
# integrator, watchdogs). The silo twin (twin/) builds on it.
add_library(silotwin_dem
  src/engine.cpp
  src/engine_state.cpp
  src/forces.cpp
  src/integrator.cpp
  src/neighbour_list.cpp
  src/material.cpp
  src/packing.cpp)
target_include_directories(silotwin_dem PUBLIC include)
target_link_libraries(silotwin_dem PUBLIC silotwin_core silotwin_flags PRIVATE fmt::fmt)
if(SILOTWIN_OPENMP AND TARGET OpenMP::OpenMP_CXX)
  target_link_libraries(silotwin_dem PUBLIC OpenMP::OpenMP_CXX)
endif()
# The batched pair kernel is a `#pragma omp simd` loop (also without OpenMP); sqrt vectorises only
# without errno (the engine never reads errno).
target_compile_options(silotwin_dem PRIVATE -fopenmp-simd -fno-math-errno)
