// The checks a run makes before anything is connected or created (validate.hpp).
#include "hilbench/bench/validate.hpp"

#include <filesystem>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/paths.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

void check_units_fit_station(const SimConfig& sim, const StationConfig& st) {
  for (size_t i = 0; i < sim.units.size(); ++i) {
    const auto& u = sim.units[i];
    const std::string where = sim.file + ":" + std::to_string(u.line) + ": unit " +
                              std::to_string(i + 1) + " (" + u.serial_number + ")";
    if (i >= st.magnetometers.size())
      throw ProfileError(where + " is more units than the station declares (" +
                         std::to_string(st.magnetometers.size()) + " magnetometers in " + st.file +
                         ")");
    const auto& m = st.magnetometers[i];
    if (u.bus.empty() != (m.port.device_id < 0))
      throw ProfileError(where +
                         (u.bus.empty() ? " has a port of its own" : " is on a shared line") +
                         " where the station's place at " + st.file + ":" + std::to_string(m.line) +
                         (u.bus.empty() ? " is on a shared line" : " is a port of its own"));
  }
}

OfflineCheck check_offline(const OfflineInputs& in) {
  OfflineCheck c;
  // Each part on its own, so one mistake does not hide the next.
  auto attempt = [&](auto&& fn) {
    try {
      fn();
    } catch (const std::exception& e) {
      c.problems.push_back(e.what());
    }
  };
  attempt([&] { c.profile = load_profile(in.profile_path); });
  if (in.sim)
    attempt([&] {
      const std::string p =
          in.sim_config.empty() ? core::fixtures_dir() + "/sim/default.yaml" : in.sim_config;
      c.sim = load_sim_config(p);
      c.sim->file = fs::absolute(p).string();
    });
  if (!in.station_config.empty()) {
    attempt([&] { c.station = load_station_config(in.station_config); });
    if (c.station && in.devices_given)
      c.problems.push_back(in.station_config +
                           ": a station file names the devices; give no --turntable, --hmr2300r "
                           "or --bn250 beside it");
    if (c.station && c.profile)
      for (const auto& m : c.station->magnetometers)
        if (m.model != c.profile->mag.model)
          c.problems.push_back(c.station->file + ":" + std::to_string(m.line) + ": a " + m.model +
                               " on a station whose profile configures a " + c.profile->mag.model);
    if (c.station && c.sim) attempt([&] { check_units_fit_station(*c.sim, *c.station); });
  }
  c.table_config = in.table_config;
  if (c.table_config.empty() && c.station && !in.sim) c.table_config = c.station->table_config;
  if (!in.verify_with.empty())
    attempt([&] {
      try {
        analysis::calibration_from_json(load_json_file(in.verify_with));
      } catch (const std::exception& e) {
        throw ProfileError(std::string("--verify-with: ") + e.what());
      }
    });
  if (!c.profile) return c;
  auto against = [&](const turntable::TableLimits& limits, const std::string& from) {
    c.limits_from.push_back(from);
    for (auto& v : limit_violations(*c.profile, limits)) c.problems.push_back(std::move(v));
  };
  if (!c.table_config.empty()) {
    attempt([&] { against(load_table_config(c.table_config), c.table_config); });
  } else if (in.need_table_limits) {
    c.problems.push_back(
        "a run on real hardware needs --table-config FILE (the table's limits) or a station file "
        "naming one");
  }
  if (c.sim) against(c.sim->table, c.sim->file + " (the simulated table)");
  return c;
}

}  // namespace hilbench::bench
