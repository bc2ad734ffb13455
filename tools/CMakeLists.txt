# The silotwin executable: one file per subcommand (registered in the table in silotwin.cpp).
add_executable(silotwin silotwin.cpp)
target_link_libraries(silotwin PRIVATE silotwin_core CLI11::CLI11 spdlog::spdlog fmt::fmt)
add_subdirectory(report)  # silotwin_report and its plotly.js asset

target_sources(silotwin PRIVATE check.cpp simulate.cpp calibrate.cpp fit.cpp report.cpp sweep.cpp
                               interrupt.cpp)
target_link_libraries(silotwin PRIVATE silotwin_twin silotwin_calibration silotwin_calibration_twin
                      silotwin_parallel silotwin_study
                      silotwin_report nlohmann_json::nlohmann_json)
target_sources(silotwin PRIVATE track.cpp render.cpp)
target_sources(silotwin PRIVATE calibrate_camera.cpp)
target_link_libraries(silotwin PRIVATE silotwin_vision)
