silotwin_add_tests(calibration_tests
  SOURCES fitted_laws_test.cpp fit_cli_test.cpp dem_calibration_test.cpp calibrate_cli_test.cpp
  LIBS silotwin_calibration silotwin_core fmt::fmt nlohmann_json::nlohmann_json
  LABELS calibration)
