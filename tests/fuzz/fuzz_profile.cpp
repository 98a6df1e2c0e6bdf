// libFuzzer target: the profile loader (YAML, steps, limits) on arbitrary text.
#include "fuzz_file.hpp"
#include "hilbench/bench/profile.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzFile f(data, size);
  HILBENCH_FUZZ_LOADER(hilbench::bench::load_profile(f.path()));
  return 0;
}
