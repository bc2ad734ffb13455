# The silotwin executable: one file per subcommand (registered in the table in silotwin.cpp).
add_executable(silotwin silotwin.cpp)
target_link_libraries(silotwin PRIVATE silotwin_core CLI11::CLI11 spdlog::spdlog)
target_sources(silotwin PRIVATE check.cpp)
add_subdirectory(report)  # silotwin_report and its plotly.js asset
target_sources(silotwin PRIVATE report.cpp)
target_link_libraries(silotwin PRIVATE silotwin_report)
target_sources(silotwin PRIVATE simulate.cpp)
target_link_libraries(silotwin PRIVATE silotwin_twin)
target_sources(silotwin PRIVATE fit.cpp)
target_link_libraries(silotwin PRIVATE silotwin_calibration nlohmann_json::nlohmann_json fmt::fmt)
target_sources(silotwin PRIVATE simulate.cpp)
target_link_libraries(silotwin PRIVATE silotwin_twin)
target_sources(silotwin PRIVATE calibrate.cpp)
target_link_libraries(silotwin PRIVATE silotwin_calibration_twin)
add_subdirectory(report)  # silotwin_report and its plotly.js asset
target_sources(silotwin PRIVATE report.cpp)
target_link_libraries(silotwin PRIVATE silotwin_report)
