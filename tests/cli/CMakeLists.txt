silotwin_add_tests(cli_tests SOURCES cli_test.cpp LIBS silotwin_core)
add_dependencies(cli_tests silotwin)
