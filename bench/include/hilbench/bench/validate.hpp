#pragma once
// Every check a run can make without a connection: the profile, the table's limits it must fit,
// the sim config, the station file and how they go together, a calibration to verify with.
// `hilbench validate` prints what it finds; `run` makes the same checks before it creates a run
// folder or a database row, so a usage mistake leaves nothing behind.
#include <optional>
#include <string>
#include <vector>

#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/bench/station_file.hpp"

namespace hilbench::bench {

struct OfflineInputs {
  std::string profile_path;
  bool sim = false;
  std::string sim_config;      // with sim; empty: fixtures/sim/default.yaml
  std::string table_config;    // a real table's limits
  std::string station_config;  // the bench's devices (and its table config)
  bool devices_given = false;  // --turntable/--hmr2300r/--bn250 given (refused beside a station)
  std::string verify_with;     // a calibration.json
  /// A run on real hardware needs the table's limits (--table-config or the station's); validate
  /// alone checks against whatever limits it is given.
  bool need_table_limits = false;
};

struct OfflineCheck {
  std::optional<Profile> profile;
  std::optional<SimConfig> sim;
  std::optional<StationFile> station_file;
  std::string table_config;              // the one used (given, or the station's)
  std::vector<std::string> limits_from;  // which limits the steps were checked against
  std::vector<std::string> problems;     // "file:line: reason", in the order found
};

/// Loads and cross-checks; never throws for a problem in the inputs (it is in `problems`).
OfflineCheck check_offline(const OfflineInputs& in);

/// A profile's limits against the measurement registry and the run that would judge them, each
/// "file:line: reason": a name it does not know ("did you mean"), a unit other than the
/// measurement's, a measurement this kind of run cannot produce (unless the limit's `modes:`
/// leave it out), one whose needs the profile or the sim config do not meet (a roll rate step, a
/// moving receiver, --verify-with), a mag_rate_hz the station's shared lines cannot reach; and a
/// profile whose steps turn the table about fewer than two axes (no calibration).
std::vector<std::string> limit_problems(const Profile& p, bool simulated,
                                        const std::optional<SimConfig>& sim,
                                        const std::optional<StationFile>& st, bool verify_with);

/// A simulated run on a station's layout: each simulated unit takes the station's next place, on
/// its own port or on a shared line as that place is; throws ProfileError for a unit beyond the
/// last place or on the wrong kind of place.
void check_units_fit_station(const SimConfig& sim, const StationFile& st);

}  // namespace hilbench::bench
