# The report: curve comparison, master-curve fit and hashing against analytic values (fast), and the
# sample report rendered in headless Chromium through the CLI (about 10 s; label browser).
add_library(silotwin_report_samples STATIC sample_runs.cpp)
target_link_libraries(silotwin_report_samples PUBLIC silotwin_core PRIVATE silotwin_flags fmt::fmt)
target_compile_definitions(silotwin_report_samples PRIVATE SILOTWIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

silotwin_add_tests(report_tests
  SOURCES curves_test.cpp master_curve_test.cpp sha256_test.cpp report_test.cpp
  LIBS silotwin_report silotwin_report_samples fmt::fmt
  LABELS report)
add_dependencies(report_tests silotwin)  # the master curve against `silotwin fit mastercurve`
silotwin_add_tests(report_browser_tests
  SOURCES browser_test.cpp
  LIBS silotwin_report silotwin_report_samples fmt::fmt
  LABELS browser)
add_dependencies(report_browser_tests silotwin)
