silotwin_add_tests(study_tests SOURCES study_test.cpp claims_test.cpp LIBS silotwin_study
                   LABELS study)
# End to end through the CLI, with mpirun (Open MPI, from scripts/setup) against the local pool.
silotwin_add_tests(sweep_cli_tests SOURCES sweep_cli_test.cpp LIBS silotwin_study silotwin_core fmt::fmt
                   LABELS study)
add_dependencies(sweep_cli_tests silotwin)
