#pragma once
// The run engine: connect -> identify and configure devices -> home -> steps -> safe stop ->
// analysis -> verdict. Teardown (table stopped, streams stopped, files closed) runs on every path.
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "hilbench/bench/profile.hpp"

namespace hilbench::bench {

struct RunOptions {
  std::string profile_path;
  std::string out_dir;
  bool sim = false;
  std::string sim_config;  // empty: fixtures/sim/default.yaml
  uint64_t seed = 1;
  double time_scale = 100;  // simulated seconds per wall second (sim mode); see docs/method.md
  std::string turntable_uri, hmr2300r_dev, bn250_dev;
  int hmr2300r_baud = 19200, bn250_baud = 9600;
  std::string unit = "unknown", station = "unknown", operator_name = "unknown";
  bool quiet = false;
  std::string db_path = "runs/hilbench.db";  // results database; empty: none
  /// Second pass: an earlier run's calibration.json, applied to this run's samples and judged
  /// against the table's truth (measurements verify_residual_rms_pct, verify_norm_error_rms_pct).
  std::string verify_with;
  /// Hardware mode: the table's limits (YAML, the `turntable:` section of a sim config).
  std::string table_config;
  /// Hardware mode: asked once limits are checked and before anything moves; false aborts the run.
  std::function<bool(const Profile&, const std::string& turntable_uri)> confirm_motion =
      [](const Profile&, const std::string&) { return false; };
  /// Sim mode: called once the simulated devices serve (tests inject faults through it).
  std::function<void(class SimWorld&)> on_sim_started;
};

struct RunResult {
  std::string outcome;  // PASS, FAIL, ERROR, ABORTED
  std::string reason;
  std::string run_dir;
  double simulated_seconds = 0;
  double wall_seconds = 0;
  int64_t db_row = 0;  // id of the run in the results database (0: not recorded)
};

/// Runs a profile end to end. Never throws for device or analysis failures: they become ERROR or
/// ABORTED with the reason (a bad profile or an existing run folder is thrown as ProfileError
/// before anything starts).
RunResult run_profile(const RunOptions& opt);

/// Recomputes calibration, filter, measurements and verdict from a run folder's CSV files.
/// Writes calibration.json, filtered.csv and results.json; returns the results document.
nlohmann::json analyze_run_dir(const std::string& run_dir, const Profile& profile,
                               const nlohmann::json& manifest);

/// Asks the run to stop (Ctrl-C): the engine tears down and records ABORTED.
void request_abort(const std::string& reason);

}  // namespace hilbench::bench
