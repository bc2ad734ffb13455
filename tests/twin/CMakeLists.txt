silotwin_add_tests(twin_tests
  SOURCES scene_test.cpp series_test.cpp snapshot_test.cpp simulate_test.cpp forced_test.cpp
          deposition_test.cpp checkpoint_test.cpp cost_test.cpp silo_test.cpp
  LIBS silotwin_twin
  LABELS twin)
target_include_directories(twin_tests PRIVATE ${PROJECT_SOURCE_DIR}/twin/src)  # silo_test: the twin's silo
add_dependencies(twin_tests silotwin)  # the checkpoint test runs and kills `silotwin simulate`
# Physics validations of a minute or more each (Beverloo, forced discharge, LIGGGHTS comparison);
# the Beverloo fit is the calibration module's.
silotwin_add_tests(twin_long_tests
  SOURCES simulate_long_test.cpp forced_long_test.cpp
  LIBS silotwin_twin silotwin_calibration
  LABELS long)
# Numerical stress tests (issue 8): step limit, overweights, friction and restitution extremes,
# overlapping insertion; each runs stably within its energy bound or stops with the watchdog.
silotwin_add_tests(stress_tests
  SOURCES stress_test.cpp
  LIBS silotwin_twin
  LABELS stress)
