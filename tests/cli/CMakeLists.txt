silotwin_add_tests(cli_tests SOURCES test_cli.cpp LIBS silotwin_core)
add_dependencies(cli_tests silotwin)
