silotwin_add_tests(core_tests
  SOURCES test_experiment.cpp test_timeseries.cpp test_calibration_file.cpp test_toml_reader.cpp test_fuzz_corpus.cpp
          test_curves.cpp
  LIBS silotwin_core)
