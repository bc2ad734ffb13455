# Writes the version source (core/src/version.cpp.in) with the commit the build is made from. Run
# as a script (cmake -P) at every build, not only at configure time, so that a binary built after
# a commit or an edit says so; configure_file rewrites the file only when its text changes, so an
# unchanged tree recompiles nothing. Inputs: IN, OUT, SOURCE_DIR, PROJECT_VERSION,
# CMAKE_BUILD_TYPE, SILOTWIN_ARCH.
execute_process(COMMAND git describe --always --dirty WORKING_DIRECTORY ${SOURCE_DIR}
                OUTPUT_VARIABLE SILOTWIN_GIT_DESCRIBE OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT SILOTWIN_GIT_DESCRIBE)
  set(SILOTWIN_GIT_DESCRIBE "no git")
endif()
configure_file(${IN} ${OUT} @ONLY)
