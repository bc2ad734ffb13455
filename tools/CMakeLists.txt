# The silotwin executable: one file per subcommand (registered in the table in silotwin.cpp).
add_executable(silotwin silotwin.cpp)
target_link_libraries(silotwin PRIVATE silotwin_core CLI11::CLI11 spdlog::spdlog)
target_sources(silotwin PRIVATE check.cpp)
target_sources(silotwin PRIVATE track.cpp)
target_sources(silotwin PRIVATE render.cpp)
target_link_libraries(silotwin PRIVATE silotwin_vision)
