# One test executable per module folder; ctest sees every GoogleTest case (gtest_discover_tests).
include(GoogleTest)

# silotwin_add_tests(<name> SOURCES ... LIBS ... [LABELS <one label, e.g. long>])
function(silotwin_add_tests name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main silotwin_flags)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_FUNCTION_LIST_DIR})  # support/*.hpp
  target_compile_definitions(${name} PRIVATE
    SILOTWIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    SILOTWIN_BINARY="$<TARGET_FILE:silotwin>")
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  # CMake 3.25's gtest_discover_tests flattens a list in PROPERTIES, so one label per executable:
  # refuse more rather than silently keep the first.
  list(LENGTH ARG_LABELS n_labels)
  if(n_labels GREATER 1)
    message(FATAL_ERROR "silotwin_add_tests(${name}): one label per test executable (got ${ARG_LABELS})")
  endif()
  # A fresh build has no timings for ctest to order the tests by: the long validations get a high
  # COST, so that `ctest -j` starts them first and the quick tests fill the other cores beside them
  # instead of leaving the longest one to run alone at the end.
  set(properties COST 1)
  if(ARG_LABELS STREQUAL "long")
    set(properties COST 1000)
  endif()
  # An empty LABELS "" would vanish from the list and make the next word, COST, the label.
  if(ARG_LABELS)
    list(APPEND properties LABELS ${ARG_LABELS})
  endif()
  gtest_discover_tests(${name} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
                       PROPERTIES ${properties} DISCOVERY_TIMEOUT 60)
endfunction()

foreach(module core cli parallel dem twin vision calibration report study)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()

# Every fuzz target's kept corpus, replayed through the target's own input function (tests/fuzz/;
# the experiment corpus has its own replay in core/). Compiled without libFuzzer, the entry points
# renamed so that the four targets link into one executable.
silotwin_add_tests(fuzz_replay_tests
  SOURCES fuzz/replay_test.cpp fuzz/fuzz_scene.cpp fuzz/fuzz_packing.cpp fuzz/fuzz_timeseries.cpp
          fuzz/fuzz_video.cpp
  LIBS silotwin_twin silotwin_vision spdlog::spdlog
  LABELS fuzz)
foreach(target scene packing timeseries video)
  string(SUBSTRING ${target} 0 1 first)
  string(TOUPPER ${first} first)
  string(SUBSTRING ${target} 1 -1 rest)
  set_source_files_properties(fuzz/fuzz_${target}.cpp PROPERTIES COMPILE_DEFINITIONS
    "LLVMFuzzerTestOneInput=Fuzz${first}${rest};LLVMFuzzerInitialize=Fuzz${first}${rest}Initialize")
endforeach()
