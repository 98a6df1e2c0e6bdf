#pragma once
// What a run tells the world while it runs: its stages, steps, the samples each unit has sent,
// measurements and verdicts. The terminal's progress line and the production records are
// observers; a live station view is one more. Observers are called from the run engine's thread,
// but for on_table, on_mag and on_gnss, which come from the logging threads as the data arrives (an
// observer that takes them guards its own state); one that is slow slows the run (lockstep: the
// simulated time waits for it, nothing is lost).
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilbench/core/outcome.hpp"
#include "hilbench/sensors/devices.hpp"

namespace hilbench::bench {

struct RunResult;

/// Time left in wall seconds, what the operator waits: the profile's time left at the pace the run
/// has kept since its first step (a simulated run goes faster than real time, a real one at 1x).
/// Fed each step's start; for the progress line and the station view alike.
class WallPace {
 public:
  /// Seconds left, or a negative number while too little has passed to say.
  double left_s(double t_s, double total_s) {
    const auto now = std::chrono::steady_clock::now();
    if (t0_s_ < 0) t0_s_ = t_s, wall0_ = now;
    const double wall_s = std::chrono::duration<double>(now - wall0_).count();
    if (!(t_s - t0_s_ > 0 && wall_s > 0.2)) return -1;
    return std::max(0.0, total_s - t_s) * wall_s / (t_s - t0_s_);
  }

 private:
  double t0_s_ = -1;
  std::chrono::steady_clock::time_point wall0_;
};

class RunObserver {
 public:
  virtual ~RunObserver() = default;
  /// A stage begins: "connect", "configure sensors", "start logging", "home", "steps",
  /// "teardown", "write files", "analyse", "record".
  virtual void on_stage(const std::string& /*stage*/) {}
  /// A line of news ("connecting: turntable modbus-tcp://...").
  virtual void on_line(const std::string& /*text*/) {}
  /// Detail the terminal shows only with --verbose (settings read back, limits, counts); run.log
  /// keeps it.
  virtual void on_detail(const std::string& /*text*/) {}
  /// Something went wrong that does not change the verdict (a record not stored, a file not
  /// written): said on the terminal whatever --quiet says.
  virtual void on_warning(const std::string& /*text*/) {}
  /// Step `index` (1-based) of `count` starts at t_s of the run's clock; total_s: the profile's
  /// nominal length.
  virtual void on_step(size_t /*index*/, size_t /*count*/, const std::string& /*label*/,
                       double /*t_s*/, double /*total_s*/) {}
  /// A unit is identified: its place on the table (1-based, the station file's order), the serial
  /// it reports and the port it is on (a shared line's device ID after '#').
  virtual void on_unit_identified(size_t /*slot*/, const std::string& /*serial*/,
                                  const std::string& /*port*/) {}
  /// How much a unit has sent so far (at each step).
  virtual void on_samples(const std::string& /*unit*/, size_t /*samples*/,
                          uint64_t /*dropped_bytes*/) {}
  /// The table's angles as polled (roll, pitch, yaw; every 40 ms of the run's clock), from the
  /// table poller's thread.
  virtual void on_table(double /*t_s*/, const std::array<double, 3>& /*pos_deg*/) {}
  /// Samples a unit has just sent, from its logger's thread.
  virtual void on_mag(const std::string& /*unit*/, const std::vector<sensors::MagSample>& /*got*/) {
  }
  /// Fixes the receiver has just sent, from its logger's thread.
  virtual void on_gnss(const std::vector<sensors::GnssFix>& /*got*/) {}
  /// A unit stopped sending or its port went; the others go on unless the profile says otherwise.
  virtual void on_unit_failed(const std::string& /*unit*/, const std::string& /*why*/) {}
  /// One measurement of one unit, with its limits and outcome (results.json's form).
  virtual void on_measurement(const std::string& /*unit*/, const nlohmann::json& /*m*/) {}
  virtual void on_unit_verdict(const std::string& /*unit*/, core::Outcome /*verdict*/,
                               const std::string& /*reason*/) {}
  /// The run is over: its folder is complete (manifest.json, results.json).
  virtual void on_finished(const RunResult& /*result*/, const nlohmann::json& /*manifest*/,
                           const nlohmann::json& /*results*/) {}
};

}  // namespace hilbench::bench
