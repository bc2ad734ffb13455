# Benchmarks: run time against error, never part of the test suite.
foreach(module dem twin vision calibration full_size)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
add_custom_target(benches)
add_dependencies(benches calibration_bench dem_discharge_bench full_size_liggghts_data
                 vision_track_benchmark)
