#pragma once
// Production records: every run (whatever its outcome) in an SQLite database (WAL mode) with its
// unit, station, code version and every measurement; and a JUnit XML file per run for CI systems.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace hilbench::bench {

/// A database locked by another process is waited for (up to 5 minutes, said on stderr every 10 s);
/// this (async-signal-safe, from a signal handler) makes a wait under way give up at once.
void stop_database_waits() noexcept;

/// Appends a run to the database at db_path (created with its schema if new). `manifest` and
/// `results` are the run folder's documents. Returns the run's row id. Throws std::runtime_error
/// naming the file.
int64_t record_run(const std::string& db_path, const std::string& run_dir,
                   const nlohmann::json& manifest, const nlohmann::json& results);

struct HistoryRow {
  int64_t id;
  std::string start_utc, unit, station, profile, outcome, reason, run_dir;
  int measurements, failed;
};
/// Runs in the database, newest first; unit empty = all units.
std::vector<HistoryRow> run_history(const std::string& db_path, const std::string& unit,
                                    int limit = 50);

/// One unit's part of junit.xml: its serial number and its results.json.
struct JunitSuite {
  std::string unit;
  nlohmann::json results;
};

/// Writes junit.xml: a testsuite per unit, one test case per measurement (failure when outside
/// its limits), and one for the unit's run when it ended ERROR or ABORTED.
void write_junit(const std::string& path, const nlohmann::json& manifest,
                 const std::vector<JunitSuite>& suites);

}  // namespace hilbench::bench
