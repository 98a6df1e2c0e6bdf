// The checks a run makes before anything is connected or created (validate.hpp).
#include "hilbench/bench/validate.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <set>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/measurements.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/verdict.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

void check_units_fit_station(const SimConfig& sim, const StationFile& st) {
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

namespace {

// The samples per second each unit on a shared line can give: every unit polled in turn, as the
// run does (run.cpp: at most the profile's rate). Keyed by the line's device; empty without one.
struct LineRate {
  std::string where;  // "station.yaml:7" or "sim.yaml:12"
  std::string device;
  size_t units = 0;
  int baud = 0;
  int rate_hz = 0;
};

std::vector<LineRate> line_rates(const Profile& p, const std::optional<SimConfig>& sim,
                                 const std::optional<StationFile>& st) {
  std::vector<LineRate> lines;
  auto add = [&](const std::string& where, const std::string& device, int baud) {
    for (auto& l : lines)
      if (l.device == device) {
        ++l.units;
        return;
      }
    lines.push_back({where, device, 1, baud, 0});
  };
  if (sim) {
    for (const auto& u : sim->units)
      if (!u.bus.empty()) add(sim->file + ":" + std::to_string(u.line), u.bus, u.baud);
  } else if (st) {
    for (const auto& m : st->magnetometers)
      if (m.port.device_id >= 0)
        add(st->file + ":" + std::to_string(m.line), m.port.device, m.port.baud);
  }
  const auto& model = sensors::magnetometer_model(p.mag.model);
  for (auto& l : lines) {
    const double round_s = static_cast<double>(l.units) * model.poll_time_s(p.mag, l.baud);
    l.rate_hz = std::max(1, std::min(p.mag.rate_hz, static_cast<int>(1.0 / round_s)));
  }
  return lines;
}

// The table axes a profile turns (0 roll, 1 pitch, 2 yaw): a move's target that differs from the
// attitude before it (the run homes the table first: 0, 0, 0), a sine, a rate.
std::set<int> axes_turned(const Profile& p) {
  std::set<int> turned;
  std::array<double, 3> at{0, 0, 0};
  for (const Step& s : p.steps) {
    if (s.kind == Step::Kind::kMove) {
      for (int a = 0; a < 3; ++a)
        if (std::abs(s.target_deg[a] - at[a]) > 1e-9) turned.insert(a);
      at = s.target_deg;
    } else if ((s.kind == Step::Kind::kSine && s.amplitude_deg != 0) ||
               (s.kind == Step::Kind::kRate && s.rate_dps != 0)) {
      turned.insert(s.axis);
    }
  }
  return turned;
}

constexpr const char* kAxisNames[3] = {"roll", "pitch", "yaw"};

}  // namespace

std::vector<std::string> limit_problems(const Profile& p, bool simulated,
                                        const std::optional<SimConfig>& sim,
                                        const std::optional<StationFile>& st, bool verify_with) {
  std::vector<std::string> out;
  const std::string kind = simulated ? "a simulated run" : "a hardware run";
  bool spins = false;
  for (const Step& s : p.steps)
    spins |= s.kind == Step::Kind::kRate && s.axis == 0 && s.rate_dps != 0;
  const bool moving = sim && std::hypot(sim->site.vn_mps, sim->site.ve_mps) >= 0.5;
  const auto lines = line_rates(p, sim, st);
  for (const Limit& lim : p.limits) {
    const std::string at = lim.file + ":" + std::to_string(lim.line) + ": ";
    const MeasurementInfo* m = find_measurement(lim.name);
    if (!m) {
      out.push_back(unknown_measurement_text(lim));
      continue;
    }
    if (!lim.unit.empty() && lim.unit != m->unit)
      out.push_back(at + "limit on '" + lim.name + "' in '" + lim.unit + "': it is measured in '" +
                    std::string(m->unit) + "'");
    if (!limit_applies(lim, simulated)) continue;  // `modes:` leaves this kind of run out
    if (!(simulated ? m->simulated : m->hardware)) {
      out.push_back(at + "limit on '" + lim.name + "', which " + kind + " cannot produce (" +
                    availability_text(*m) + "); give the limit `modes: [" +
                    (simulated ? "hardware" : "simulated") + "]` if it is meant for those only");
      continue;
    }
    if (m->needs == "a roll rate step" && !spins)
      out.push_back(at + "limit on '" + lim.name +
                    "', which needs a roll rate step: the profile has none");
    else if (m->needs == "a moving receiver" && simulated && !moving)
      out.push_back(at + "limit on '" + lim.name + "', which needs a moving receiver: " +
                    (sim ? sim->file : std::string("the sim config")) +
                    "'s site stands still (fixtures/sim/moving_receiver.yaml moves)");
    else if (m->needs == "--verify-with" && !verify_with)
      out.push_back(at + "limit on '" + lim.name + "', which needs --verify-with CALIBRATION.json");
    if (lim.name == "mag_rate_hz" && lim.low)
      for (const auto& l : lines)
        if (l.rate_hz < *lim.low)
          out.push_back(at + "mag_rate_hz " + limit_text(lim.low, lim.high, lim.unit) +
                        " cannot be reached: " + std::to_string(l.units) +
                        " units polled in turn on " + l.device + " at " + std::to_string(l.baud) +
                        " baud (" + l.where + ") give " + std::to_string(l.rate_hz) +
                        " samples/s each");
  }
  // The calibration every verdict rests on needs the sensor turned about two axes at least: the
  // field along the one axis a single rotation leaves fixed is never seen from the other side.
  if (const auto turned = axes_turned(p); turned.size() < 2) {
    std::string which;
    for (int a : turned) which = kAxisNames[a];
    const int line = p.steps.empty() ? 1 : p.steps.front().line;
    out.push_back(p.file + ":" + std::to_string(line) +
                  ": the attitudes do not determine the calibration: " +
                  (which.empty() ? std::string("no step turns the table")
                                 : "every step turns only about " + which) +
                  " (an ellipsoid fit needs turns about two axes at least)");
  }
  return out;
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
          in.sim_config.empty() ? app::fixtures_dir() + "/sim/default.yaml" : in.sim_config;
      c.sim = load_sim_config(p);
      c.sim->file = fs::absolute(p).string();
    });
  if (!in.station_config.empty()) {
    attempt([&] { c.station_file = load_station_file(in.station_config); });
    if (c.station_file && in.devices_given)
      c.problems.push_back(in.station_config +
                           ": a station file names the devices; give no --turntable, --hmr2300r "
                           "or --bn250 beside it");
    if (c.station_file && c.profile)
      for (const auto& m : c.station_file->magnetometers)
        if (m.model != c.profile->mag.model)
          c.problems.push_back(c.station_file->file + ":" + std::to_string(m.line) + ": a " +
                               m.model + " on a station whose profile configures a " +
                               c.profile->mag.model);
    if (c.station_file && c.sim) attempt([&] { check_units_fit_station(*c.sim, *c.station_file); });
  }
  c.table_config = in.table_config;
  if (c.table_config.empty() && c.station_file && !in.sim)
    c.table_config = c.station_file->table_config;
  if (!in.verify_with.empty())
    attempt([&] {
      try {
        analysis::calibration_from_json(load_json_file(in.verify_with));
      } catch (const std::exception& e) {
        throw ProfileError(std::string("--verify-with: ") + e.what());
      }
    });
  if (!c.profile) return c;
  attempt([&] {
    for (auto& p :
         limit_problems(*c.profile, in.sim, c.sim, c.station_file, !in.verify_with.empty()))
      c.problems.push_back(std::move(p));
  });
  auto against = [&](const turntable::TableLimits& limits, const std::string& from) {
    c.limits_from.push_back(from);
    for (auto& v : limit_violations(*c.profile, limits)) c.problems.push_back(std::move(v));
  };
  if (!c.table_config.empty()) {
    attempt([&] { against(load_table_config(c.table_config), c.table_config); });
  } else if (in.need_table_limits && (in.station_config.empty() || c.station_file)) {
    // (A station file that did not load has said why: it may well name one.)
    c.problems.push_back(
        "a run on real hardware needs --table-config FILE (the table's limits) or a station file "
        "naming one");
  }
  if (c.sim) against(c.sim->table, c.sim->file + " (the simulated table)");
  return c;
}

}  // namespace hilbench::bench
