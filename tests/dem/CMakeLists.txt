silotwin_add_tests(silotwin_dem_tests
  SOURCES collision_test.cpp
  LIBS silotwin_dem
  LABELS dem)
