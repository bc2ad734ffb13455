# Compiler flags shared by every silotwin target, through the interface target silotwin_flags.
add_library(silotwin_flags INTERFACE)
target_compile_options(silotwin_flags INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                       -Wno-sign-conversion -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual)
if(SILOTWIN_WERROR)
  target_compile_options(silotwin_flags INTERFACE -Werror)
endif()

# -O3 for Release; -march as chosen by SILOTWIN_ARCH (see the top-level CMakeLists).
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O3 -g -DNDEBUG")
if(SILOTWIN_ARCH)
  target_compile_options(silotwin_flags INTERFACE -march=${SILOTWIN_ARCH})
endif()

if(SILOTWIN_SANITIZE)
  target_compile_options(silotwin_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer
                         -fno-sanitize-recover=undefined)
  target_link_options(silotwin_flags INTERFACE -fsanitize=address,undefined)
endif()
