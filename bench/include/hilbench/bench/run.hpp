#pragma once
// The run engine: connect -> identify and configure devices -> home -> steps -> safe stop ->
// analysis -> verdict. Teardown (table stopped, streams stopped, files closed) runs on every path.
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilbench/analysis/field.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/bench/events.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/core/outcome.hpp"

namespace hilbench::bench {

/// One run's stop: whoever holds it (the command line's signal handler, the station's Stop, the
/// simulated clock's stall handler) stops that run and no other. A stop asked before the run
/// starts is kept (it ends ABORTED before anything moves). The first reason is the one recorded.
class StopHandle {
 public:
  /// Asks the run to stop: the engine tears down and records ABORTED with the reason.
  void request(const std::string& reason);
  /// The same from a signal handler (async-signal-safe: atomic stores only); `reason` must outlive
  /// the run (a string literal).
  void request_from_signal(const char* reason) noexcept;
  bool requested() const noexcept { return requested_.load(); }
  /// The first reason asked ("aborted by the operator" when none was given); "" until asked.
  std::string reason() const;

 private:
  std::atomic<bool> requested_{false};
  std::atomic<const char*> signal_reason_{nullptr};
  mutable std::mutex m_;
  std::string reason_;
};

struct RunOptions {
  std::string profile_path;
  std::string out_dir;
  bool sim = false;
  std::string sim_config;  // empty: fixtures/sim/default.yaml
  uint64_t seed = 1;
  /// Sim mode runs on a lockstep virtual clock (docs/lockstep.md): 0 goes as fast as the host
  /// allows, K > 0 paces it to at most K x real time. Neither changes any number.
  double time_scale = 0;
  /// Sim mode on the host's clock scaled by this factor instead (> 0): the old, load-dependent
  /// way, kept only to measure against (tests/bench/bench_run.cpp).
  double wall_clock_scale = 0;
  /// Hardware: the turntable's URI and the GNSS receiver's serial port (its model: the profile's
  /// gnss.model, sensors/devices.hpp).
  std::string turntable_uri, gnss_dev;
  /// Hardware: the magnetometers' serial ports (one unit each; --hmr2300r gives one).
  std::vector<std::string> magnetometer_devs;
  /// The line speeds the ports are opened at (the devices' power-up rates).
  int mag_baud = 19200, gnss_baud = 9600;
  std::string unit = "unknown", station = "unknown", operator_name = "unknown";
  /// What a typed or scanned `unit` is: "serial" (the unit's own serial: a run whose device reports
  /// another is refused before motion) or "fixture" (a fixture or batch ID, recorded beside the
  /// serial the device reports). A station file's `typed_id:` sets it.
  std::string typed_id = "serial";
  std::string db_path = "runs/hilbench.db";  // results database; empty: none
  /// The per-sample CSVs (mag, truth, table, filtered) as .csv.gz (gzip -6; pandas reads them as
  /// they are, MATLAB after gunzip): a long run's folder about 4x smaller. The manifest says which.
  bool compress = false;
  /// Second pass: an earlier run's calibration.json, applied to this run's samples and judged
  /// against the table's truth (measurements verify_residual_rms_pct, verify_norm_error_rms_pct).
  std::string verify_with;
  /// Hardware mode: the table's limits (YAML, the `turntable:` section of a sim config).
  std::string table_config;
  /// Hardware mode: a station file (station.hpp) naming the turntable, the units, the receiver
  /// and the table's limits, instead of the flags for each.
  std::string station_config;
  /// Hardware mode: asked once limits are checked and before anything moves; false aborts the run.
  std::function<bool(const Profile&, const std::string& turntable_uri)> confirm_motion =
      [](const Profile&, const std::string&) { return false; };
  /// Sim mode: called once the simulated devices serve (tests inject faults through it).
  std::function<void(class SimWorld&)> on_sim_started;
  /// Sim mode: things that happen to the simulated world at an instant of simulated time (a fault
  /// at t = 5 s), the same instant in every run whatever the host's load.
  struct SimEvent {
    double t_s;
    std::function<void(class SimWorld&)> fn;
  };
  std::vector<SimEvent> sim_events;
  /// Told of the run's events as it goes (besides the progress line and the records).
  std::vector<RunObserver*> observers;
  /// This run's stop (shared with whoever may ask it); none given: the run makes its own, which
  /// only its own faults use.
  std::shared_ptr<StopHandle> stop;
};

/// One unit's outcome in a run.
struct UnitResult {
  std::string serial;                             // as the device reported it
  core::Outcome verdict = core::Outcome::kError;  // INTERRUPTED: recovered after a crash
  std::string reason;
  std::string dir;         // its folder (the run folder itself for a one-unit run)
  nlohmann::json results;  // its results.json
  int64_t db_row = 0;
};

struct RunResult {
  core::Outcome outcome = core::Outcome::kError;  // the worst unit's, or how the run ended early
  std::string reason;
  std::vector<UnitResult> units;
  std::string run_dir;
  bool simulated = false;        // a --sim run (its time is the simulated world's)
  double simulated_seconds = 0;  // the bench's time the run took (simulated or real)
  double wall_seconds = 0;
  double live_wall_seconds = 0;  // the run's devices phase (connect to teardown), without analysis
  int64_t db_row = 0;            // id of the run in the results database (0: not recorded)
};

/// Runs a profile end to end. Never throws for device or analysis failures: they become ERROR or
/// ABORTED with the reason (a bad profile or an existing run folder is thrown as ProfileError
/// before anything starts).
RunResult run_profile(const RunOptions& opt);

/// Where the receiver was: the first valid fix (site of the reference field) and how many.
/// A valid fix's time, height and NED velocity (vd NaN where the receiver does not give it: NMEA;
/// vn, ve from speed and course then).
struct GnssTrackPoint {
  double t_s = 0, alt_hae_m = 0, vn_mps = 0, ve_mps = 0, vd_mps = 0;
};
struct GnssSite {
  double lat = 0, lon = 0, alt_hae = 0;  // the first valid fix: where the reference field is
  std::string date;
  size_t fixes = 0;
  std::vector<GnssTrackPoint> track;  // every valid fix, in order
};

/// One unit's data for the analysis, as values: its mag.csv, the table's table.csv and the GNSS
/// site, each as the run folder has them (a live run and a re-analysis give the same numbers), the
/// field model (loaded once for all of a run's units), and its counts (mag_dropped_bytes,
/// mag_samples_sent).
struct UnitInput {
  std::string mag_csv;      // the unit's mag.csv: read in passes, never held whole
  const app::Table& table;  // table.csv's polls
  GnssSite site;
  const analysis::ReferenceField& field;  // the reference field's model (WMM)
  nlohmann::json counts;
  double rate_hz = 0;  // its samples' rate (0: the profile's; a polled unit: its poll rate)
};

/// Calibration, filter, measurements and verdict of one unit; writes calibration.json,
/// filtered.csv and results.json into out_dir and returns results.json's document. `manifest`
/// gives the record's keys (unit, station, code_version, ...) and verify_with. Memory: the sample
/// times and fields (32 bytes a sample) while the fits run, then passes over mag.csv; the truth
/// comes from the table's polls where it is needed, never a per-sample copy.
nlohmann::json analyze_unit(const UnitInput& in, const Profile& profile,
                            const nlohmann::json& manifest, const std::string& out_dir);

/// Recomputes calibration, filter, measurements and verdict from a run folder's CSV files.
/// Writes calibration.json, filtered.csv and results.json; returns the results document.
nlohmann::json analyze_run_dir(const std::string& run_dir, const Profile& profile,
                               const nlohmann::json& manifest);

/// The run's results.json from its units': the worst verdict (PASS < FAIL < ERROR < ABORTED), a
/// reason naming the units that did not pass, and `units: [{serial, verdict, reason}]`.
nlohmann::json run_results(const std::vector<UnitResult>& units, const nlohmann::json& manifest);

/// The words for a signal that stops a run (async-signal-safe): SIGHUP is "hang-up (SIGHUP: the
/// terminal or session closed)", and so on for SIGINT, SIGTERM and SIGQUIT.
const char* stop_signal_reason(int sig) noexcept;

/// The key that locks a turntable among this host's processes (app::DeviceLock): a Modbus TCP
/// controller by host, port and unit, an RTU or CAN one by its line.
std::string turntable_lock_key(const std::string& uri);

}  // namespace hilbench::bench
