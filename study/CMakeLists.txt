# silotwin_study: studies (a base scene and its variations), their sweep over a job pool into one
# directory, and the analysis of the study's claims over a finished sweep.
add_library(silotwin_study src/study.cpp src/sweep.cpp)
target_include_directories(silotwin_study PUBLIC include)
target_link_libraries(silotwin_study
  PUBLIC silotwin_twin silotwin_parallel silotwin_core silotwin_flags tomlplusplus::tomlplusplus
  PRIVATE silotwin_calibration silotwin_report fmt::fmt spdlog::spdlog nlohmann_json::nlohmann_json)
