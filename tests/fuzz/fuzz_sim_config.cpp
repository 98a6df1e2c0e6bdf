// libFuzzer target: the simulator's config loader (units, buses, site, table limits).
#include "fuzz_file.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/simworld.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzFile f(data, size);
  HILBENCH_FUZZ_LOADER(hilbench::bench::load_sim_config(f.path()));
  return 0;
}
