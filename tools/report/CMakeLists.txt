# silotwin_report: the HTML report (experiment and simulation side by side). A library beside the
# CLI rather than a top-level module: it serves one subcommand, and its assets (package.json for
# plotly.js) live with it. The page inlines plotly.js, installed here by `npm ci` into the ignored
# node_modules/ and copied by the build to <build>/share/silotwin/, where the CLI finds it next to
# its executable (<build>/bin/silotwin).
add_library(silotwin_report
  src/analysis.cpp
  src/curves.cpp
  src/figures.cpp
  src/html.cpp
  src/inputs.cpp
  src/plot.cpp
  src/sha256.cpp)
target_include_directories(silotwin_report PUBLIC include)
target_link_libraries(silotwin_report
  PUBLIC silotwin_core silotwin_calibration nlohmann_json::nlohmann_json
  PRIVATE silotwin_flags OpenSSL::Crypto fmt::fmt)

set(SILOTWIN_PLOTLY_SOURCE
    ${CMAKE_CURRENT_SOURCE_DIR}/node_modules/plotly.js-basic-dist-min/plotly-basic.min.js)
set(SILOTWIN_PLOTLY_JS ${CMAKE_BINARY_DIR}/share/silotwin/plotly-basic.min.js
    CACHE INTERNAL "the plotly.js bundle the report inlines")
if(EXISTS ${SILOTWIN_PLOTLY_SOURCE})
  add_custom_command(OUTPUT ${SILOTWIN_PLOTLY_JS}
    COMMAND ${CMAKE_COMMAND} -E copy ${SILOTWIN_PLOTLY_SOURCE} ${SILOTWIN_PLOTLY_JS}
    DEPENDS ${SILOTWIN_PLOTLY_SOURCE}
    COMMENT "Copying plotly.js for silotwin report")
  add_custom_target(silotwin_report_assets DEPENDS ${SILOTWIN_PLOTLY_JS})
  add_dependencies(silotwin_report silotwin_report_assets)
else()
  message(WARNING "plotly.js is not installed (${SILOTWIN_PLOTLY_SOURCE}): `silotwin report` "
                  "will refuse to run and its browser tests will fail. Run "
                  "`npm ci --prefix ${CMAKE_CURRENT_SOURCE_DIR}` and re-run cmake.")
endif()
