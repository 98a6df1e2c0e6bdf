// libFuzzer target: the station file loader (turntable URI, units on ports and buses, receiver).
#include "fuzz_file.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/station_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzFile f(data, size);
  HILBENCH_FUZZ_LOADER(hilbench::bench::load_station_file(f.path()));
  return 0;
}
