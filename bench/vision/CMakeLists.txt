# Run time against error of the piston trackers, with decoding alone as the physical limit.
# The OpenCV-tracker baseline (KCF, from opencv_contrib's tracking module) is linked here only.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc video tracking)
add_executable(vision_track_benchmark track_benchmark.cpp)
target_link_libraries(vision_track_benchmark PRIVATE silotwin_vision silotwin_flags opencv_tracking
                      opencv_video)
# The reference apparatus is the vision tests' own (tests/support/reference_apparatus.hpp).
target_include_directories(vision_track_benchmark PRIVATE ${PROJECT_SOURCE_DIR}/tests)
set_target_properties(vision_track_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
