#pragma once
// Test profiles (YAML): sensor settings, a list of motion steps, and acceptance limits. Parsed and
// validated completely before anything moves; every error is "file:line: message".
#include <array>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "hilbench/core/error.hpp"
#include "hilbench/sensors/devices.hpp"
#include "hilbench/turntable/axis.hpp"

namespace hilbench::bench {

class ProfileError : public Error {
 public:
  using Error::Error;
};

/// One acceptance limit on a measurement (OpenHTF-style): pass when low <= value <= high; a value
/// within `marginal` of a bound passes but is flagged MARGINAL.
struct Limit {
  std::string name;
  std::string unit;
  std::optional<double> low, high;
  double marginal = 0;
  // Which runs it applies to (`modes: [simulated]`, `[hardware]`; both when not given): a limit
  // on what only the simulator can know (eq 2's true path) need not fail a hardware run.
  bool simulated = true, hardware = true;
  std::string file;  // where it was written (the profile or its limits_file)
  int line = 0;
};

/// An expanded step: what the table does, at which profile line it was written.
struct Step {
  enum class Kind { kMove, kHold, kSine, kRate } kind = Kind::kHold;
  std::array<double, 3> target_deg{};  // move: roll, pitch, yaw
  double rate_dps = 0, accel_dps2 = 0;
  double duration_s = 0;  // hold, sine, rate
  int axis = 0;           // sine, rate
  double amplitude_deg = 0, frequency_hz = 0, offset_deg = 0;
  int line = 0;
  std::string label;
};

struct Profile {
  std::string file;
  std::string name;
  std::string description;
  /// The `sensors:` section: the magnetometer's model, format and rate; the receiver's rate, line
  /// speed (0: the model's choice for the rate) and output ("nmea", or "ubx": NAV-PVT on, NMEA
  /// off).
  sensors::MagSettings mag;
  sensors::GnssSettings gnss;
  /// Several units on the table: a unit that stops sending fails alone ("continue", the default)
  /// or stops the run for all ("abort").
  std::string on_unit_failure = "continue";
  std::vector<Step> steps;
  std::vector<Limit> limits;
  /// Calibration quality gates that are reported but do not fail the run (`informational_gates:`).
  std::vector<std::string> informational_gates;
  std::string sha256;  // of the file's bytes

  /// Simulated seconds the steps take at most (moves at their trapezoid time).
  double nominal_duration_s() const;
  /// The same per step, in order (their sum is nominal_duration_s()).
  std::vector<double> step_durations_s() const;
};

/// "move", "hold", "sine" or "rate".
const char* step_kind_name(Step::Kind k);
/// What a step is called in progress lines and on the station page: its label, else its kind.
std::string step_label(const Step& s);

/// Parses and validates syntax, keys, types and ranges; throws ProfileError("file:line: ...").
Profile load_profile(const std::string& path);

/// Checks every step against the table's limits before anything moves; throws ProfileError naming
/// the first offending step's line, the axis, the value and the limit.
void check_against_limits(const Profile& p, const turntable::TableLimits& limits);
/// Every step beyond the table's limits, each as "file:line: step N: axis ... limit".
std::vector<std::string> limit_violations(const Profile& p, const turntable::TableLimits& limits);

/// Time a trapezoidal move of `distance_deg` takes at rate and acceleration limits.
double move_time_s(double distance_deg, double rate_dps, double accel_dps2);

std::string sha256_hex(const std::string& bytes);

}  // namespace hilbench::bench

namespace YAML {
class Node;
}

namespace hilbench::bench {

/// Loads a YAML file; a missing file, one that is not a regular file (a FIFO, a device) or larger
/// than 8 MiB, or a syntax error is a ProfileError "file[:line]: ...".
YAML::Node load_yaml_file(const std::string& path);
/// Throws ProfileError unless path is a regular file of at most max_bytes.
void check_regular_file(const std::string& path, uintmax_t max_bytes);

}  // namespace hilbench::bench
