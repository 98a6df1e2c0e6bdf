#pragma once
// The production record of every run, in one schema on SQLite or PostgreSQL (docs/records.md):
// units, runs (one row per unit of a run, keyed by the run's UUID and the unit), measurements with
// their limits and outcomes, and each unit's calibration. The schema is versioned; opening a
// database brings an older schema up to this one (in one transaction) and refuses a newer one.
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilbench/records/database.hpp"

namespace hilbench::records {

/// This build's schema. 0: the SQLite files before versions (no run UUIDs, no calibrations).
inline constexpr int kSchemaVersion = 1;

struct Measurement {
  std::string name, unit, outcome;
  std::optional<double> value, low, high, marginal;
};

/// A unit's calibration as production programs it: calibrated = matrix * (raw - offset).
struct Calibration {
  std::string method;
  bool accepted = false;  // every quality gate passed
  std::array<double, 3> offset{};
  std::array<double, 9> matrix{};  // row-major
  std::optional<double> field_gauss, residual_rms_pct, sphere_coverage, condition;
  nlohmann::json document;  // the unit's calibration.json as written
};

struct UnitRecord {
  std::string unit, run_dir, outcome, reason;
  std::vector<Measurement> measurements;
  std::optional<Calibration> calibration;
};

/// A run: what is common to its units, and each unit's part.
struct RunRecord {
  std::string run_uuid, station, operator_name, profile, profile_sha256, code_version, mode, seed,
      start_utc, end_utc;
  std::optional<double> simulated_seconds;
  std::vector<UnitRecord> units;
};
nlohmann::json to_json(const RunRecord& r);
/// Throws std::invalid_argument naming the field for a record that is not true to the vocabulary
/// (check_record), like every record the store is given.
RunRecord run_record_from_json(const nlohmann::json& j);

/// The outcomes a run or a unit can end with, in rank order (a run's is its worst unit's).
const std::vector<std::string>& outcomes();
bool is_outcome(const std::string& s);
/// "8-4-4-4-12" lowercase or uppercase hex digits (RFC 9562's text form).
bool is_uuid(const std::string& s);
/// Throws std::invalid_argument for a malformed run_uuid, a unit outcome outside outcomes(), a
/// measurement outcome other than PASS, MARGINAL, FAIL, UNCHECKED or empty, or no units; `where`
/// begins the message (a file or a record's name).
void check_record(const RunRecord& r, const std::string& where);

/// A UUID (RFC 9562 version 4) from the system's random source.
std::string random_uuid();
/// A UUID named by `name` (SHA-256 based, RFC 9562 version 8): the same name, the same UUID. A run
/// folder from before run UUIDs is known by its path this way.
std::string name_uuid(const std::string& name);

struct HistoryRow {
  int64_t id = 0;
  std::string run_uuid, start_utc, unit, station, profile, outcome, reason, run_dir;
  int measurements = 0, failed = 0;
};

/// Empty strings match anything. Dates are ISO 8601 (YYYY-MM-DD or YYYY-MM-DDTHH:MM:SSZ), UTC;
/// `until` is inclusive (a date: the whole day).
struct Filter {
  std::string unit, station, outcome, since, until;
  std::string mode;     // "simulated" or "hardware"; empty: both
  std::string profile;  // a profile's name; empty: every profile
  int limit = 50;       // history only; <= 0: no limit
};
/// Checks a filter's dates; throws std::invalid_argument naming the field.
void check_filter(const Filter& f);

/// One value of a measurement, with what it was judged against.
struct MeasuredValue {
  std::string station, unit, start_utc, outcome;
  double value = 0;
  std::optional<double> low, high;
  std::string profile;  // the profile the run was judged by
};

struct StoredCalibration {
  std::string unit, run_uuid, run_dir, station, start_utc;
  Calibration calibration;
};

class Store {
 public:
  /// Connects and brings the schema to kSchemaVersion. Throws Unreachable (try later: the record
  /// goes to the outbox) or std::runtime_error (a wrong URI, a newer schema).
  explicit Store(const std::string& where);
  ~Store();
  Connection& connection() { return *c_; }
  /// The schema version the database had when opened (0: before versions; -1: empty).
  int found_version() const { return found_; }

  /// Stores the runs in one transaction. A run whose UUID is stored already is skipped (sending
  /// twice stores once). Returns, per run, its units' row ids (empty when it was there before).
  std::vector<std::vector<int64_t>> put(const std::vector<RunRecord>& runs);

  /// Runs (one row per unit), newest first.
  std::vector<HistoryRow> history(const Filter& f);
  /// The names of the measurements stored, sorted.
  std::vector<std::string> measurement_names();
  /// Every stored value of a measurement in time order (unit/station/date filters apply).
  void each_value(const std::string& measurement, const Filter& f,
                  const std::function<void(const MeasuredValue&)>& each);
  /// The latest calibration of `unit` that passed its quality gates.
  std::optional<StoredCalibration> latest_calibration(const std::string& unit);

 private:
  std::unique_ptr<Connection> c_;
  int found_ = -1;
};

/// The schema version of an open database: -1 empty, 0 before versions, else the stored one.
int schema_version(Connection& c);

}  // namespace hilbench::records
