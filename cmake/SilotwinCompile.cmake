# Compiler flags shared by every silotwin target, through the interface target silotwin_flags.
add_library(silotwin_flags INTERFACE)
target_compile_options(silotwin_flags INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                       -Wno-sign-conversion -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual)
# GCC 12 reports false -Wrestrict positives inside libstdc++'s std::string at -O3 (GCC bug 105329).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  target_compile_options(silotwin_flags INTERFACE -Wno-restrict)
endif()
if(SILOTWIN_WERROR)
  target_compile_options(silotwin_flags INTERFACE -Werror)
endif()

# Release is CMake's own "-O3 -DNDEBUG"; RelWithDebInfo is raised from CMake's -O2 to -O3, so that
# a profile shows the code that runs. Both stay cache values: a plain set() here would shadow the
# -DCMAKE_CXX_FLAGS_RELEASE=... of the sanitizer and fuzz builds (scripts/setup, scripts/fuzz), which
# then silently compiled at -O3. -march as chosen by SILOTWIN_ARCH (see the top-level CMakeLists).
if(CMAKE_CXX_FLAGS_RELWITHDEBINFO STREQUAL "-O2 -g -DNDEBUG")
  set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O3 -g -DNDEBUG" CACHE STRING
      "Flags used by the CXX compiler during RELWITHDEBINFO builds." FORCE)
endif()
if(SILOTWIN_ARCH)
  target_compile_options(silotwin_flags INTERFACE -march=${SILOTWIN_ARCH})
endif()

if(SILOTWIN_SANITIZE)
  target_compile_options(silotwin_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer
                         -fno-sanitize-recover=undefined)
  target_link_options(silotwin_flags INTERFACE -fsanitize=address,undefined)
  # ASan's instrumentation makes GCC's -Wmaybe-uninitialized report libstdc++ internals (std::function
  # inside std::regex) that are initialised; the sanitizers themselves check the real thing.
  target_compile_options(silotwin_flags INTERFACE -Wno-maybe-uninitialized)
endif()

if(SILOTWIN_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "SILOTWIN_FUZZ needs clang (CXX=clang++); see scripts/fuzz")
  endif()
  # Coverage instrumentation for libFuzzer in every library, plus the sanitizers that turn silent
  # memory errors and undefined behaviour into findings.
  target_compile_options(silotwin_flags INTERFACE -fsanitize=fuzzer-no-link,address,undefined
                         -fno-sanitize-recover=undefined -g)
  target_link_options(silotwin_flags INTERFACE -fsanitize=address,undefined)
endif()
