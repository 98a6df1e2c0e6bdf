add_executable(wmm_cof_convert tools/wmm_cof_convert.cpp)
set_target_properties(wmm_cof_convert PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tools)
add_custom_command(
  OUTPUT ${HILBENCH_MAGNETIC_DIR}/wmm2025.wmm ${HILBENCH_MAGNETIC_DIR}/wmm2025.wmm.cof
  COMMAND ${CMAKE_COMMAND} -E make_directory ${HILBENCH_MAGNETIC_DIR}
  COMMAND wmm_cof_convert ${HILBENCH_FIXTURES_DIR}/wmm/WMM2025.COF ${HILBENCH_MAGNETIC_DIR} wmm2025
  DEPENDS wmm_cof_convert ${HILBENCH_FIXTURES_DIR}/wmm/WMM2025.COF
  COMMENT "Converting WMM2025.COF to GeographicLib's format")
add_custom_target(hilbench_wmm ALL DEPENDS ${HILBENCH_MAGNETIC_DIR}/wmm2025.wmm)

add_library(hilbench_analysis STATIC
  src/field.cpp src/calibration.cpp src/attitude.cpp src/filter.cpp src/metrics.cpp src/timing.cpp)
target_include_directories(hilbench_analysis PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(hilbench_analysis PUBLIC hilbench_core Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE GeographicLib::GeographicLib)
add_dependencies(hilbench_analysis hilbench_wmm)
