// Whole simulated runs, in process: the lockstep clock beside the old scaled wall clock (100x), on
// an idle host and beside two busy processes (issue 12). Counters:
//   x_real_time       simulated seconds / wall seconds, connection and analysis included
//   x_real_time_live  the same for the devices phase alone (connect to teardown)
//   samples_lost      magnetometer samples sent but not logged
//   passed            1 when the run's verdict was PASS
// Run: build/bin/bench_run (each case runs 3 times; the busy processes are killed after each).
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <vector>

#include "hilbench/app/paths.hpp"
#include "hilbench/bench/run.hpp"
#include "support/cpu_burners.hpp"

using namespace hilbench;

namespace {
const char* kProfiles[] = {"acceptance", "calibration", "short"};

}  // namespace

// range(0): profile; range(1): 0 lockstep, K > 0 the scaled wall clock at K x; range(2): busy
// processes beside the run.
static void BM_Run(benchmark::State& state) {
  const std::string profile = kProfiles[state.range(0)];
  int n = 0;
  double x = 0, x_live = 0, lost = 0, passed = 0;
  for (auto _ : state) {
    bench::RunOptions o;
    o.profile_path = app::fixtures_dir() + "/profiles/" + profile + ".yaml";
    o.out_dir = "/tmp/hilbench_bench_run_" + std::to_string(::getpid()) + "_" + std::to_string(n++);
    std::filesystem::remove_all(o.out_dir);
    o.sim = true;
    o.db_path.clear();
    o.wall_clock_scale = static_cast<double>(state.range(1));
    bench::RunResult r;
    {
      hilbench::testing::CpuBurners busy(static_cast<int>(state.range(2)));
      r = bench::run_profile(o);
    }
    const auto man = nlohmann::json::parse(std::ifstream(o.out_dir + "/manifest.json"));
    x += r.simulated_seconds / r.wall_seconds;
    x_live += r.simulated_seconds / r.live_wall_seconds;
    lost += man["counts"].value("mag_samples_sent", 0.0) - man["counts"].value("mag_samples", 0.0);
    passed += r.outcome == hilbench::core::Outcome::kPass;
    std::filesystem::remove_all(o.out_dir);
  }
  const double runs = static_cast<double>(n);
  state.counters["x_real_time"] = x / runs;
  state.counters["x_real_time_live"] = x_live / runs;
  state.counters["samples_lost"] = lost / runs;
  state.counters["passed"] = passed / runs;
  state.SetLabel(
      profile +
      (state.range(1) ? ", wall clock x" + std::to_string(state.range(1)) : ", lockstep") +
      (state.range(2) ? ", 2 busy processes" : ", idle"));
}
BENCHMARK(BM_Run)
    ->ArgsProduct({{0, 1, 2}, {0, 100}, {0, 2}})
    ->Iterations(3)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();

// Several units on the acceptance profile (issue 13's goal: 8 units, 0 lost, >= 50x real time),
// beside one unit in the same run. range(0): units; range(1): 1 = all on one RS-485 line.
static void BM_Units(benchmark::State& state) {
  const int units = static_cast<int>(state.range(0));
  const bool line = state.range(1) != 0;
  const std::string cfg = "/tmp/hilbench_bench_units_" + std::to_string(::getpid()) + ".yaml";
  {
    std::ofstream o(cfg);
    o << "magnetometer: {format: binary, rate_hz: 154, baud: 19200}\nunits:\n";
    for (int i = 0; i < units; ++i)
      o << "  - {serial_number: BENCH-" << i << ", hard_iron_gauss: [" << 0.01 * i
        << ", -0.05, 0.1]" << (line ? ", bus: b, device_id: " + std::to_string(i + 1) : "")
        << "}\n";
  }
  int n = 0;
  double x = 0, lost = 0, passed = 0, rate = 0;
  for (auto _ : state) {
    bench::RunOptions o;
    // On a line each unit gets what the line allows: the short profile, without acceptance's
    // 150-158 Hz limit on the rate.
    o.profile_path =
        app::fixtures_dir() + (line ? "/profiles/short.yaml" : "/profiles/acceptance.yaml");
    o.sim_config = cfg;
    o.out_dir =
        "/tmp/hilbench_bench_units_" + std::to_string(::getpid()) + "_" + std::to_string(n++);
    std::filesystem::remove_all(o.out_dir);
    o.sim = true;
    o.db_path.clear();
    const auto r = bench::run_profile(o);
    const auto man = nlohmann::json::parse(std::ifstream(o.out_dir + "/manifest.json"));
    x += r.simulated_seconds / r.wall_seconds;
    for (const auto& u : man["units"]) {
      lost += u["counts"].value("mag_samples_sent", 0.0) - u["counts"].value("mag_samples", 0.0);
      rate = u.value("rate_hz", 0.0);
    }
    passed += r.outcome == hilbench::core::Outcome::kPass;
    std::filesystem::remove_all(o.out_dir);
  }
  std::filesystem::remove(cfg);
  state.counters["x_real_time"] = x / n;
  state.counters["samples_lost"] = lost / n;
  state.counters["passed"] = passed / n;
  state.counters["rate_hz_per_unit"] = rate;
  state.SetLabel(std::to_string(units) +
                 (line ? " units on one RS-485 line, short" : " units, acceptance") +
                 ", lockstep, idle");
}
BENCHMARK(BM_Units)
    ->Args({1, 0})
    ->Args({4, 0})
    ->Args({8, 0})
    ->Args({4, 1})
    ->Iterations(2)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();
