cmake_minimum_required(VERSION 3.25)
# C is enabled because Debian's VTK exports an MPI C target (docs/vtk.md).
project(hilbench VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
# The static libraries also go into the plots module (bench/CMakeLists.txt).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
# ./hilbench builds on the machine that runs it, so the vector units it has are used (fits of 10^6
# samples run ~1.5x faster). AVX-512 stays off: GCC 12's avx512 intrinsics header raises hundreds of
# false -Wmaybe-uninitialized warnings through Eigen.
option(HILBENCH_NATIVE "Optimise for this machine's CPU" ON)
if(HILBENCH_NATIVE)
  add_compile_options(-march=native -mno-avx512f)
endif()

# The sanitizer pass of `./hilbench test` (build-asan/): the unit and integration tests under
# AddressSanitizer and UndefinedBehaviorSanitizer, any report an error.
option(HILBENCH_SANITIZE "Build with ASan and UBSan" OFF)
if(HILBENCH_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(PkgConfig REQUIRED)
# run.log and station.log: spdlog (Debian's compiled library, with its fmt).
find_package(spdlog REQUIRED)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)

find_path(GEOGRAPHICLIB_INCLUDE_DIR GeographicLib/MagneticModel.hpp REQUIRED)
find_library(GEOGRAPHICLIB_LIBRARY NAMES GeographicLib REQUIRED)
add_library(GeographicLib::GeographicLib UNKNOWN IMPORTED)
set_target_properties(GeographicLib::GeographicLib PROPERTIES
  IMPORTED_LOCATION ${GEOGRAPHICLIB_LIBRARY}
  INTERFACE_INCLUDE_DIRECTORIES ${GEOGRAPHICLIB_INCLUDE_DIR})

# Where the run-time data lives: the checked-in fixtures, and the build's converted WMM model.
set(HILBENCH_FIXTURES_DIR ${CMAKE_SOURCE_DIR}/fixtures)
set(HILBENCH_MAGNETIC_DIR ${CMAKE_BINARY_DIR}/share/magnetic)

# Git describe, taken at configure time and refreshed on every build.
add_custom_target(hilbench_version ALL
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DOUT=${CMAKE_BINARY_DIR}/generated/hilbench/version.hpp
          -P ${CMAKE_SOURCE_DIR}/cmake/version.cmake
  BYPRODUCTS ${CMAKE_BINARY_DIR}/generated/hilbench/version.hpp)
add_library(hilbench_version_header INTERFACE)
target_include_directories(hilbench_version_header INTERFACE $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated>)
add_dependencies(hilbench_version_header hilbench_version)

add_subdirectory(core)
add_subdirectory(analysis)
add_subdirectory(turntable)
add_subdirectory(sensors)
add_subdirectory(records)
add_subdirectory(bench)
add_subdirectory(station)

# The test suite needs GoogleTest and Google Benchmark (./hilbench test installs them); with
# BUILD_TESTING=OFF (the package's build) neither is looked for and the program alone is built, as
# it is when either is missing.
option(BUILD_TESTING "Build the test suite" ON)
set(HILBENCH_TESTS_BUILT OFF CACHE INTERNAL "")
if(BUILD_TESTING)
  find_package(GTest)
  find_package(benchmark)
  if(GTest_FOUND AND benchmark_FOUND)
    set(HILBENCH_TESTS_BUILT ON CACHE INTERNAL "")
    enable_testing()
    add_subdirectory(tests)
  else()
    message(STATUS "tests not built: GoogleTest or Google Benchmark missing (./hilbench test installs them)")
  endif()
endif()
include(cmake/install.cmake)
