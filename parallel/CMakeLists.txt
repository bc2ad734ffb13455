# silotwin_parallel: the job pool that spreads independent jobs (a sweep's runs, a calibration's
# replays) over threads or MPI ranks, and the byte layout of the jobs' inputs and outputs.
add_library(silotwin_parallel src/local_pool.cpp src/schedule.cpp src/wire.cpp)
target_include_directories(silotwin_parallel PUBLIC include)
target_link_libraries(silotwin_parallel
  PUBLIC silotwin_core silotwin_flags
  PRIVATE fmt::fmt Threads::Threads)
if(SILOTWIN_MPI)
  target_sources(silotwin_parallel PRIVATE src/mpi_pool.cpp)
  target_link_libraries(silotwin_parallel PRIVATE MPI::MPI_C)
  # The C API from C++: without these, mpi.h pulls in the deprecated C++ bindings' library.
  target_compile_definitions(silotwin_parallel PRIVATE OMPI_SKIP_MPICXX MPICH_SKIP_MPICXX)
else()
  target_sources(silotwin_parallel PRIVATE src/no_mpi.cpp)
endif()
