silotwin_add_tests(silotwin_dem_tests
  SOURCES collision_test.cpp contact_law_test.cpp friction_test.cpp engine_test.cpp walls_test.cpp packing_test.cpp
          dissipation_test.cpp
  LIBS silotwin_dem
  LABELS dem)
# The 1e5-step energy-drift run is the slow one (label long); its 1e4-step version runs always.
silotwin_add_tests(silotwin_dem_long_tests
  SOURCES energy_long_test.cpp
  LIBS silotwin_dem
  LABELS long)
