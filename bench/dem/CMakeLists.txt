# The silotwin side of bench/dem_vs_liggghts: the anchor discharge scene on an imported packing.
add_executable(dem_discharge_bench dem_discharge_bench.cpp)
target_link_libraries(dem_discharge_bench PRIVATE silotwin_dem CLI11::CLI11 fmt::fmt silotwin_flags)
