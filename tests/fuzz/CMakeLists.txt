# Fuzz targets, built with clang's libFuzzer (+ ASan/UBSan) apart from the main build:
#   cmake -S tests/fuzz -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ && cmake --build build/fuzz
#   build/fuzz/fuzz_hmr2300r -max_total_time=600 corpus_dir/    (a longer run; see tests/fuzz/run.sh)
cmake_minimum_required(VERSION 3.25)
project(hilbench_fuzz CXX)
set(CMAKE_CXX_STANDARD 20)
set(ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../..)
set(FLAGS -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
add_library(sensors_fuzz STATIC ${ROOT}/sensors/src/hmr2300r.cpp ${ROOT}/sensors/src/bn250.cpp
            ${ROOT}/sensors/src/serial.cpp ${ROOT}/bench/core/src/clock.cpp)
target_include_directories(sensors_fuzz PUBLIC ${ROOT}/sensors/include ${ROOT}/bench/core/include)
target_compile_options(sensors_fuzz PRIVATE -g -O1 -fsanitize=fuzzer-no-link,address,undefined)
target_link_options(sensors_fuzz PUBLIC -fsanitize=address,undefined)
find_package(Threads REQUIRED)
find_library(GEOGRAPHICLIB_LIBRARY NAMES GeographicLib REQUIRED)  # NAV-SOL's ECEF -> geodetic
target_link_libraries(sensors_fuzz PUBLIC Threads::Threads ${GEOGRAPHICLIB_LIBRARY})
foreach(t fuzz_hmr2300r fuzz_nmea fuzz_ubx)
  add_executable(${t} ${t}.cpp)
  target_compile_options(${t} PRIVATE ${FLAGS})
  target_link_options(${t} PRIVATE ${FLAGS})
  target_link_libraries(${t} PRIVATE sensors_fuzz)
endforeach()
