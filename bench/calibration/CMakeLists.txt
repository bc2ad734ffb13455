add_executable(calibration_bench dem_calibration_bench.cpp)
# The toy replay of the tests stands in for the DEM: the benchmark measures the calibration's own
# cost (replays needed) and accuracy against the replay noise, not the engine's speed.
target_include_directories(calibration_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/calibration)
target_link_libraries(calibration_bench PRIVATE silotwin_calibration silotwin_core fmt::fmt
                      benchmark::benchmark silotwin_flags)
