# The application's helpers, used by the run engine, the CLI and the station view alone: where the
# program finds its data (and the station view's page), run-file CSV, device locks, loadable
# modules, the allocator's settings for long runs.
add_library(hilbench_app STATIC src/csv.cpp src/lock.cpp src/module.cpp src/paths.cpp)
target_include_directories(hilbench_app PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_compile_definitions(hilbench_app PRIVATE
  HILBENCH_FIXTURES_DIR="${HILBENCH_FIXTURES_DIR}" HILBENCH_MAGNETIC_DIR="${HILBENCH_MAGNETIC_DIR}"
  HILBENCH_WEB_DIR="${CMAKE_SOURCE_DIR}/station/web")
find_package(ZLIB REQUIRED)  # .csv.gz run folders (hilbench run --compress)
target_link_libraries(hilbench_app PUBLIC hilbench_core PRIVATE ZLIB::ZLIB ${CMAKE_DL_LIBS})
