silotwin_add_tests(vision_tests
  SOURCES camera_test.cpp camera_calibration_test.cpp flow_rate_test.cpp profile_test.cpp track_accuracy_test.cpp
          track_inputs_test.cpp cli_test.cpp render_test.cpp vision_cases_test.cpp
  LIBS silotwin_vision
  LABELS vision)
