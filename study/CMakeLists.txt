# silotwin_study: studies (a base scene and its variations), their sweep over a job pool into one
# directory, and the analysis of the study's claims over a finished sweep.
add_library(silotwin_study src/study.cpp src/sweep.cpp src/claims.cpp src/claims_page.cpp)
target_include_directories(silotwin_study PUBLIC include)
target_link_libraries(silotwin_study
  PUBLIC silotwin_twin silotwin_parallel silotwin_calibration silotwin_report silotwin_core
         silotwin_flags tomlplusplus::tomlplusplus nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt spdlog::spdlog)
