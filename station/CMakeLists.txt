# The station view: cpp-httplib from Debian (compiled library, libcpp-httplib-dev) serves the page in
# web/ and the run's events as server-sent events (docs/station-view.md).
# GLOBAL: the integration tests use its client.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
# Compiled once, linked twice: into a static library for the tests, and into the module
# `hilbench station` loads on demand (libhilbench_station_view.so), so that no other command loads
# cpp-httplib and the libraries it brings (OpenSSL, zlib, brotli). The module is whole, like the
# plots': its own copy of the run engine's static libraries, every symbol resolved when it is
# linked, and nothing exported but its entry point (hilbench_station_serve). The executable exports
# nothing to it.
add_library(hilbench_station_objects OBJECT src/hub.cpp src/server.cpp)
set_target_properties(hilbench_station_objects PROPERTIES POSITION_INDEPENDENT_CODE ON
                      CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_include_directories(hilbench_station_objects PUBLIC include)
target_link_libraries(hilbench_station_objects PUBLIC hilbench_bench nlohmann_json::nlohmann_json
  PRIVATE hilbench_version_header PkgConfig::HTTPLIB spdlog::spdlog)

add_library(hilbench_station STATIC $<TARGET_OBJECTS:hilbench_station_objects>)
target_include_directories(hilbench_station PUBLIC include)
target_link_libraries(hilbench_station PUBLIC hilbench_bench nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::HTTPLIB spdlog::spdlog)

add_library(hilbench_station_view MODULE $<TARGET_OBJECTS:hilbench_station_objects>)
target_link_libraries(hilbench_station_view PRIVATE hilbench_bench PkgConfig::HTTPLIB spdlog::spdlog)
set_target_properties(hilbench_station_view PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin
                      LINKER_LANGUAGE CXX CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_link_options(hilbench_station_view PRIVATE -Wl,--exclude-libs,ALL)
# As the plots module: not under clang's sanitizers, whose runtime is linked into the executable
# alone (the module finds it there when loaded).
if(NOT (HILBENCH_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "Clang"))
  target_link_options(hilbench_station_view PRIVATE -Wl,--no-undefined)
endif()
