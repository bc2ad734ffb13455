silotwin_add_tests(calibration_tests
  SOURCES fitted_laws_test.cpp
  LIBS silotwin_calibration silotwin_core fmt::fmt
  LABELS calibration)
