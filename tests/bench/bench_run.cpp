// The acceptance profile end to end in simulated mode (issue 8: >= 50x real time on 2 cores, 0
// samples lost), at the default time scale and above it. Counters: x_real_time (simulated / wall
// seconds, connection and analysis included) and samples_lost.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "hilbench/bench/run.hpp"
#include "hilbench/core/paths.hpp"

using namespace hilbench;

static void BM_AcceptanceRun(benchmark::State& state) {
  int n = 0;
  for (auto _ : state) {
    bench::RunOptions o;
    o.profile_path = core::fixtures_dir() + "/profiles/acceptance.yaml";
    o.out_dir = "/tmp/hilbench_bench_run_" + std::to_string(::getpid()) + "_" + std::to_string(n++);
    o.sim = true;
    o.quiet = true;
    o.db_path.clear();
    o.time_scale = static_cast<double>(state.range(0));
    const auto r = bench::run_profile(o);
    const auto man = nlohmann::json::parse(std::ifstream(o.out_dir + "/manifest.json"));
    state.counters["x_real_time"] = r.simulated_seconds / r.wall_seconds;
    state.counters["samples_lost"] = man["counts"]["mag_samples_sent"].get<double>() -
                                     man["counts"]["mag_samples"].get<double>();
    if (r.outcome != "PASS") state.SkipWithError(("run: " + r.outcome + " " + r.reason).c_str());
    std::filesystem::remove_all(o.out_dir);
  }
}
BENCHMARK(BM_AcceptanceRun)
    ->Arg(100)
    ->Arg(150)
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();
