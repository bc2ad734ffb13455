silotwin_add_tests(core_tests
  SOURCES experiment_test.cpp timeseries_test.cpp calibration_file_test.cpp toml_reader_test.cpp
          fuzz_corpus_test.cpp curves_test.cpp statistics_test.cpp
  LIBS silotwin_core)
