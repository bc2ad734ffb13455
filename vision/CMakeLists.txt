# silotwin_vision: video sources, scene geometry, camera model, piston tracking, h(t) -> Q(t),
find_package(Threads REQUIRED)
# repeat averaging, and the synthetic renderer that is the tracker's test bench.
add_library(silotwin_vision
  src/camera.cpp
  src/camera_calibration.cpp
  src/flow_rate.cpp
  src/overlay.cpp
  src/piston_tracker.cpp
  src/profile.cpp
  src/refinement.cpp
  src/render.cpp
  src/render_checkerboard.cpp
  src/scene.cpp
  src/track.cpp
  src/video_source.cpp)
target_include_directories(silotwin_vision PUBLIC include)
target_include_directories(silotwin_vision SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(silotwin_vision PUBLIC silotwin_core ${OpenCV_LIBS} PRIVATE spdlog::spdlog
                      Threads::Threads Ceres::ceres)
