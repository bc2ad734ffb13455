silotwin_add_tests(study_tests SOURCES study_test.cpp LIBS silotwin_study LABELS study)
