# The silotwin executable: one file per subcommand, the table of subcommands in silotwin.cpp.
add_executable(silotwin silotwin.cpp check.cpp)
target_link_libraries(silotwin PRIVATE silotwin_core CLI11::CLI11 spdlog::spdlog)
