silotwin_add_tests(twin_tests
  SOURCES scene_test.cpp series_test.cpp snapshot_test.cpp
  LIBS silotwin_twin
  LABELS twin)
