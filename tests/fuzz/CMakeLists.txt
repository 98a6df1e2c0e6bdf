# Fuzz targets, built with clang's libFuzzer (+ ASan/UBSan) apart from the main build:
#   cmake -S tests/fuzz -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ && cmake --build build/fuzz
#   build/fuzz/fuzz_hmr2300r -max_total_time=600 corpus_dir/    (a longer run; see tests/fuzz/run.sh)
cmake_minimum_required(VERSION 3.25)
project(hilbench_fuzz CXX)
set(CMAKE_CXX_STANDARD 20)
set(ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../..)
# HILBENCH_FUZZ_ASAN=OFF: UBSan alone, ~3x the executions a second, for the long runs of slow
# targets (ASan's checks are what a short run with ASan is for).
option(HILBENCH_FUZZ_ASAN "Fuzz with AddressSanitizer" ON)
set(SAN undefined)
if(HILBENCH_FUZZ_ASAN)
  set(SAN address,undefined)
endif()
set(FLAGS -g -O1 -fsanitize=fuzzer,${SAN} -fno-sanitize-recover=undefined)
add_library(sensors_fuzz STATIC ${ROOT}/sensors/src/hmr2300r.cpp ${ROOT}/sensors/src/bn250.cpp
            ${ROOT}/sensors/src/nmea.cpp ${ROOT}/sensors/src/ubx.cpp
            ${ROOT}/core/src/serial.cpp ${ROOT}/core/src/clock.cpp)
target_include_directories(sensors_fuzz PUBLIC ${ROOT}/sensors/include ${ROOT}/core/include)
# UB in the product's own code stops the run like a crash (by default UBSan reports and goes on).
set(LIB_FLAGS -g -O1 -fsanitize=fuzzer-no-link,${SAN} -fno-sanitize-recover=undefined)
target_compile_options(sensors_fuzz PRIVATE ${LIB_FLAGS})
target_link_options(sensors_fuzz PUBLIC -fsanitize=${SAN})
find_package(Threads REQUIRED)
find_library(GEOGRAPHICLIB_LIBRARY NAMES GeographicLib REQUIRED)  # NAV-SOL's ECEF -> geodetic
target_link_libraries(sensors_fuzz PUBLIC Threads::Threads ${GEOGRAPHICLIB_LIBRARY})
foreach(t fuzz_hmr2300r fuzz_nmea fuzz_ubx)
  add_executable(${t} ${t}.cpp)
  target_compile_options(${t} PRIVATE ${FLAGS})
  target_link_options(${t} PRIVATE ${FLAGS})
  target_link_libraries(${t} PRIVATE sensors_fuzz)
endforeach()

# The configuration loaders and the simulated controller: the product's sources of those parts,
# built here with the sanitizers.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)
find_package(yaml-cpp REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
add_library(config_fuzz STATIC
  ${ROOT}/bench/app/src/csv.cpp ${ROOT}/core/src/io.cpp ${ROOT}/bench/app/src/paths.cpp
  ${ROOT}/core/src/lookup.cpp
  ${ROOT}/analysis/src/field.cpp
  ${ROOT}/turntable/src/axis.cpp ${ROOT}/turntable/src/uri.cpp ${ROOT}/turntable/src/sim.cpp
  ${ROOT}/sensors/src/devices.cpp ${ROOT}/sensors/src/capture.cpp ${ROOT}/sensors/src/bn250_sim.cpp
  ${ROOT}/bench/src/profile.cpp ${ROOT}/bench/src/verdict.cpp ${ROOT}/bench/src/measurements.cpp
  ${ROOT}/bench/src/names.cpp ${ROOT}/bench/src/station_file.cpp
  ${ROOT}/bench/src/simconfig.cpp
  ${ROOT}/bench/src/hash.cpp)
target_include_directories(config_fuzz PUBLIC ${ROOT}/bench/include ${ROOT}/bench/app/include ${ROOT}/core/include ${ROOT}/bench/src
  ${ROOT}/analysis/include ${ROOT}/turntable/include ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_compile_definitions(config_fuzz PRIVATE HILBENCH_FIXTURES_DIR="${ROOT}/fixtures"
  HILBENCH_MAGNETIC_DIR="${HILBENCH_MAGNETIC_DIR}" HILBENCH_WEB_DIR="${ROOT}/station/web")
target_compile_options(config_fuzz PRIVATE ${LIB_FLAGS})
target_link_libraries(config_fuzz PUBLIC sensors_fuzz yaml-cpp OpenSSL::Crypto PkgConfig::MODBUS
  Eigen3::Eigen nlohmann_json::nlohmann_json)
foreach(t fuzz_profile fuzz_sim_config fuzz_station fuzz_modbus_controller)
  add_executable(${t} ${t}.cpp)
  target_compile_options(${t} PRIVATE ${FLAGS})
  target_link_options(${t} PRIVATE ${FLAGS})
  target_link_libraries(${t} PRIVATE config_fuzz)
endforeach()
