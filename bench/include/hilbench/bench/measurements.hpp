#pragma once
// The measurement registry: every measurement a run can report, once (OpenHTF declares each
// measurement with its units and description). The analysis, the verdict, `validate`, the report,
// the station view and `stats` all read it, so a limit's name, its unit and where it can exist are
// checked in one place.
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace hilbench::bench {

/// Where a measurement can exist: which runs produce it.
struct MeasurementInfo {
  std::string_view name;
  std::string_view unit;  // "%", "deg", "Hz", "samples", "" (dimensionless)
  std::string_view description;
  bool simulated = true;  // produced in simulated runs (--sim)
  bool hardware = true;   // produced on real hardware (a station file, or the device flags)
  /// What else a run needs to produce it (empty: every run): "a roll rate step" (the spin
  /// measurements), "a moving receiver" (eq 2's path: the simulator knows the true path),
  /// "--verify-with" (the second pass).
  std::string_view needs;
};

/// The registry, in the order results.json lists them.
const std::vector<MeasurementInfo>& measurement_registry();

/// The entry of that name, or null.
const MeasurementInfo* find_measurement(std::string_view name);

/// The registered name nearest to `name` (edit distance at most a third of its length), for "did
/// you mean": empty when none is near.
std::string nearest_measurement(std::string_view name);

/// "mag_samples_lost" is a measurement; "simulated runs and hardware", "simulated runs only" ...
std::string availability_text(const MeasurementInfo& m);

}  // namespace hilbench::bench
