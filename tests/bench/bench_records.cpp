// Records per second into SQLite and PostgreSQL, and `stats` over many runs (issue 14).
//   PutOneByOne: a run per transaction, as a station records its run (anchor).
//   PutBatch:    200 runs per transaction, as `hilbench sync` sends an outbox.
//   ...Threads(8): eight writers at once, each with its own connection (eight stations).
//   Stats:       records::measurement_stats of one measurement over HILBENCH_BENCH_RUNS runs
//                (default 10^5), beside the database's own AVG/COUNT over the same rows (anchor).
// PostgreSQL: the server at $HILBENCH_TEST_PG (ctest's fixture, or tests/records/pg_server.sh).
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>

#include "hilbench/records/stats.hpp"
#include "hilbench/records/store.hpp"

namespace fs = std::filesystem;
namespace rec = hilbench::records;

namespace {

std::atomic<int64_t> g_serial{0};

// A run as the acceptance profile records it: 20 measurements and a calibration.
rec::RunRecord a_run(int station) {
  const int64_t n = g_serial++;
  rec::RunRecord r;
  r.run_uuid = rec::random_uuid();
  r.station = "st-" + std::to_string(station);
  r.profile = "acceptance";
  r.code_version = "bench";
  r.mode = "simulated";
  r.seed = std::to_string(n);
  char t[32];
  std::snprintf(t, sizeof t, "2026-%02d-%02dT%02d:%02d:%02dZ",
                1 + static_cast<int>(n / 2419200 % 12), 1 + static_cast<int>(n / 86400 % 28),
                static_cast<int>(n / 3600 % 24), static_cast<int>(n / 60 % 60),
                static_cast<int>(n % 60));
  r.start_utc = r.end_utc = t;
  rec::UnitRecord u{"SN-" + std::to_string(n), "/runs/" + std::to_string(n), "PASS", "", {}, {}};
  for (int m = 0; m < 20; ++m)
    u.measurements.push_back({"measurement_" + std::to_string(m), "%", "PASS",
                              1.0 + 0.01 * static_cast<double>((n * 7 + m) % 100), std::nullopt,
                              2.0, std::nullopt});
  rec::Calibration c;
  c.method = "truth";
  c.accepted = true;
  c.matrix = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  c.document = {{"method", "truth"}};
  u.calibration = c;
  r.units.push_back(std::move(u));
  return r;
}

std::string where(const std::string& backend, const char* name) {
  if (backend == "postgresql") {
    const char* pg = std::getenv("HILBENCH_TEST_PG");
    return pg ? pg : "";
  }
  return (fs::temp_directory_path() /
          ("hilbench_bench_" + std::string(name) + "_" + std::to_string(::getpid()) + ".db"))
      .string();
}

void fresh(const std::string& w) {
  if (rec::is_postgres_uri(w)) {
    rec::connect(w)->exec(
        "DROP TABLE IF EXISTS calibrations, measurements, runs, units, hilbench_schema CASCADE");
  } else {
    for (const char* ext : {"", "-wal", "-shm"}) fs::remove(w + ext);
  }
}

void put(benchmark::State& state, const std::string& backend, size_t batch) {
  const std::string w = where(backend, "put");
  if (w.empty()) return state.SkipWithError("no PostgreSQL: set HILBENCH_TEST_PG");
  if (state.thread_index() == 0) {
    fresh(w);
    rec::Store make(w);  // the schema, before the writers start
  }
  std::unique_ptr<rec::Store> s;
  int64_t runs = 0;
  for (auto _ : state) {
    if (!s) s = std::make_unique<rec::Store>(w);
    std::vector<rec::RunRecord> rs;
    for (size_t i = 0; i < batch; ++i) rs.push_back(a_run(state.thread_index()));
    s->put(rs);
    runs += static_cast<int64_t>(batch);
  }
  state.counters["runs_per_s"] =
      benchmark::Counter(static_cast<double>(runs), benchmark::Counter::kIsRate);
}

int64_t bench_runs() {
  const char* n = std::getenv("HILBENCH_BENCH_RUNS");
  return n ? std::atoll(n) : 100000;
}

// One database of bench_runs() runs per backend, made once.
std::string populated(const std::string& backend) {
  static std::map<std::string, std::string> made;
  if (made.count(backend)) return made[backend];
  const std::string w = where(backend, "stats");
  if (w.empty()) return "";
  fresh(w);
  rec::Store s(w);
  for (int64_t done = 0; done < bench_runs(); done += 500) {
    std::vector<rec::RunRecord> rs;
    for (int i = 0; i < 500 && done + i < bench_runs(); ++i) rs.push_back(a_run(i % 8));
    s.put(rs);
  }
  if (rec::is_postgres_uri(w)) s.connection().exec("ANALYZE");
  return made[backend] = w;
}

void stats(benchmark::State& state, const std::string& backend) {
  const std::string w = populated(backend);
  if (w.empty()) return state.SkipWithError("no PostgreSQL: set HILBENCH_TEST_PG");
  rec::Store s(w);
  for (auto _ : state) {
    const auto st = rec::measurement_stats(s, "measurement_3", {});
    benchmark::DoNotOptimize(st.all.mean);
  }
  state.counters["runs"] = static_cast<double>(bench_runs());
}

void stats_anchor(benchmark::State& state, const std::string& backend) {
  const std::string w = populated(backend);
  if (w.empty()) return state.SkipWithError("no PostgreSQL: set HILBENCH_TEST_PG");
  rec::Store s(w);
  for (auto _ : state) {
    const auto v = rec::scalar(s.connection(),
                               "SELECT COUNT(value) + AVG(value) FROM measurements WHERE name = $1",
                               {std::string("measurement_3")});
    benchmark::DoNotOptimize(v);
  }
  state.counters["runs"] = static_cast<double>(bench_runs());
}

}  // namespace

int main(int argc, char** argv) {
  for (const std::string b : {"sqlite", "postgresql"}) {
    benchmark::RegisterBenchmark(("PutOneByOne/" + b).c_str(), put, b, size_t{1})->UseRealTime();
    benchmark::RegisterBenchmark(("PutBatch/" + b).c_str(), put, b, size_t{200})->UseRealTime();
    benchmark::RegisterBenchmark(("PutOneByOne/" + b).c_str(), put, b, size_t{1})
        ->Threads(8)
        ->UseRealTime();
    benchmark::RegisterBenchmark(("PutBatch/" + b).c_str(), put, b, size_t{200})
        ->Threads(8)
        ->UseRealTime();
    benchmark::RegisterBenchmark(("StatsAnchorSqlAvg/" + b).c_str(), stats_anchor, b)
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("Stats/" + b).c_str(), stats, b)->Unit(benchmark::kMillisecond);
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
