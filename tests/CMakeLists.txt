# One test executable per module folder; ctest sees every GoogleTest case (gtest_discover_tests).
include(GoogleTest)

# silotwin_add_tests(<name> SOURCES ... LIBS ... [LABELS ...])
function(silotwin_add_tests name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main silotwin_flags)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_FUNCTION_LIST_DIR})  # support/*.hpp
  target_compile_definitions(${name} PRIVATE
    SILOTWIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    SILOTWIN_BINARY="$<TARGET_FILE:silotwin>")
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  gtest_discover_tests(${name} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
                       PROPERTIES LABELS "${ARG_LABELS}" DISCOVERY_TIMEOUT 60)
endfunction()

foreach(module core cli dem vision calibration)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
