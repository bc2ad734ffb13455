silotwin_add_tests(calibration_tests
  SOURCES fitted_laws_test.cpp fit_cli_test.cpp dem_calibration_test.cpp calibrate_cli_test.cpp
          replay_jobs_test.cpp
  LIBS silotwin_calibration silotwin_parallel silotwin_core fmt::fmt nlohmann_json::nlohmann_json
  LABELS calibration)
if(TARGET silotwin_calibration_twin)
  # The ReplayModel over the real twin on a few hundred grains: concurrency, stopping, failures.
  silotwin_add_tests(calibration_twin_tests
    SOURCES twin_replay_test.cpp
    LIBS silotwin_calibration_twin fmt::fmt
    LABELS calibration)
  # Synthetic truth on the real twin: a calibration of minutes.
  silotwin_add_tests(calibration_twin_long_tests
    SOURCES twin_truth_long_test.cpp
    LIBS silotwin_calibration_twin fmt::fmt
    LABELS long)
endif()
