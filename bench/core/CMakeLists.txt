add_library(hilbench_core STATIC src/clock.cpp src/csv.cpp src/io.cpp src/lock.cpp src/lookup.cpp src/module.cpp
  src/paths.cpp)
target_include_directories(hilbench_core PUBLIC include ${CMAKE_BINARY_DIR}/generated)
target_compile_definitions(hilbench_core PRIVATE
  HILBENCH_FIXTURES_DIR="${HILBENCH_FIXTURES_DIR}" HILBENCH_MAGNETIC_DIR="${HILBENCH_MAGNETIC_DIR}"
  HILBENCH_WEB_DIR="${CMAKE_SOURCE_DIR}/station/web")
find_package(ZLIB REQUIRED)  # .csv.gz run folders (hilbench run --compress)
target_link_libraries(hilbench_core PUBLIC Threads::Threads ${CMAKE_DL_LIBS} PRIVATE ZLIB::ZLIB)
add_dependencies(hilbench_core hilbench_version)
