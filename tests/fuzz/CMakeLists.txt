# libFuzzer targets for every input reader (built only with -DSILOTWIN_FUZZ=ON and clang; see
# scripts/fuzz). Each target turns bytes into one input, feeds it to the reader and accepts exactly
# two outcomes: a result, or silotwin::InputError. Anything else (a crash, another exception, a hang,
# a sanitizer report) is a finding.
function(silotwin_add_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} silotwin_flags)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(fuzzers ${name})
endfunction()

add_custom_target(fuzzers)
silotwin_add_fuzzer(fuzz_experiment SOURCES fuzz_experiment.cpp LIBS silotwin_core)
silotwin_add_fuzzer(fuzz_timeseries SOURCES fuzz_timeseries.cpp LIBS silotwin_core)
silotwin_add_fuzzer(fuzz_scene SOURCES fuzz_scene.cpp LIBS silotwin_twin)
target_compile_definitions(fuzz_scene PRIVATE SILOTWIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
silotwin_add_fuzzer(fuzz_packing SOURCES fuzz_packing.cpp LIBS silotwin_dem)
silotwin_add_fuzzer(fuzz_video SOURCES fuzz_video.cpp LIBS silotwin_vision spdlog::spdlog)
target_compile_definitions(fuzz_video PRIVATE SILOTWIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
