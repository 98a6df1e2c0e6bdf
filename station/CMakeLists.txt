# The station view: cpp-httplib from Debian (compiled library, libcpp-httplib-dev) serves the page in
# web/ and the run's events as server-sent events (docs/station-view.md).
# GLOBAL: the integration tests use its client.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
add_library(hilbench_station STATIC src/hub.cpp src/server.cpp)
target_include_directories(hilbench_station PUBLIC include)
target_link_libraries(hilbench_station PUBLIC hilbench_bench nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::HTTPLIB)
