# bench/full_size: the exchange from a silotwin snapshot to a LIGGGHTS data file, so that LIGGGHTS
# runs the same slice of the full-size discharge (see the full_size script).
add_executable(full_size_liggghts_data liggghts_data.cpp)
target_link_libraries(full_size_liggghts_data PRIVATE silotwin_core fmt::fmt silotwin_flags)
