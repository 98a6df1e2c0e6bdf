// The simulator's configuration file (fixtures/sim/*.yaml) and a hardware table's limits file:
// read and checked, every mistake with file:line, apart from the simulated world they describe.
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <set>

#include "hilbench/analysis/field.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/sensors/devices.hpp"
#include "yaml_check.hpp"

namespace hilbench::bench {

namespace {

// The sim config's file:line checks are the profile's (yaml_check.hpp).
[[noreturn]] void fail(const std::string& file, const YAML::Node& n, const std::string& msg) {
  YamlChecker{file}.fail(n, msg);
}

void check_keys(const std::string& file, const YAML::Node& n, const std::string& where,
                const std::set<std::string>& allowed) {
  if (!n.IsMap()) fail(file, n, where + ": expected a mapping");
  for (auto it = n.begin(); it != n.end(); ++it)
    if (!allowed.count(it->first.as<std::string>()))
      fail(file, it->first, where + ": unknown key '" + it->first.as<std::string>() + "'");
}

double num(const std::string& file, const YAML::Node& n, const std::string& what) {
  return YamlChecker{file}.number(n, what);
}

Eigen::Vector3d vec3(const std::string& file, const YAML::Node& n, const std::string& what) {
  if (!n.IsSequence() || n.size() != 3) fail(file, n, what + ": expected a list of 3 numbers");
  return {num(file, n[0], what), num(file, n[1], what), num(file, n[2], what)};
}

void read_unit(const std::string& path, const YAML::Node& m, const std::string& where,
               MagUnitConfig& c) {
  std::set<std::string> keys = {
      "hard_iron_gauss", "soft_iron", "misalignment_deg", "noise_gauss", "jump_rate",
      "jump_gauss",      "format",    "rate_hz",          "baud",        "frame_error_rate"};
  if (where != "magnetometer") keys.insert({"serial_number", "bus", "device_id"});
  check_keys(path, m, where, keys);
  if (m["serial_number"]) {
    c.serial_number = m["serial_number"].as<std::string>();
    if (c.serial_number.empty() || c.serial_number.find_first_of("/\\ \t") != std::string::npos ||
        c.serial_number == "." || c.serial_number == "..")
      fail(path, m["serial_number"], where + ": serial_number: a name without / or spaces");
  }
  if (m["model"]) {
    c.model = m["model"].as<std::string>();
    if (!sensors::is_magnetometer_model(c.model))
      fail(path, m["model"], where + ": model: no magnetometer model '" + c.model + "'");
  }
  if (m["device_id"]) {
    const double id = num(path, m["device_id"], "device_id");
    if (!(id >= 0 && id <= 98) || id != std::floor(id))
      fail(path, m["device_id"], where + ": device_id: a whole number from 0 to 98");
    c.device_id = static_cast<int>(id);
  }
  if (m["bus"]) {
    c.bus = m["bus"].as<std::string>();
    if (!m["device_id"]) fail(path, m["bus"], where + ": a unit on a bus needs its device_id");
  }
  if (m["hard_iron_gauss"]) c.hard_iron_gauss = vec3(path, m["hard_iron_gauss"], "hard_iron_gauss");
  if (m["soft_iron"]) {
    const auto s = m["soft_iron"];
    if (!s.IsSequence() || s.size() != 3) fail(path, s, "soft_iron: expected 3 rows of 3 numbers");
    for (int i = 0; i < 3; ++i) c.soft_iron.row(i) = vec3(path, s[i], "soft_iron row").transpose();
    if (!(std::abs(c.soft_iron.determinant()) > 1e-6))
      fail(path, s, "soft_iron: the matrix is singular");
  }
  if (m["misalignment_deg"])
    c.misalignment_deg = vec3(path, m["misalignment_deg"], "misalignment_deg");
  if (m["noise_gauss"]) c.noise_gauss = num(path, m["noise_gauss"], "noise_gauss");
  if (m["jump_rate"]) c.jump_rate = num(path, m["jump_rate"], "jump_rate");
  if (m["frame_error_rate"]) {
    c.frame_error_rate = num(path, m["frame_error_rate"], "frame_error_rate");
    if (c.frame_error_rate < 0 || c.frame_error_rate > 1)
      fail(path, m["frame_error_rate"], where + ": 0 <= frame_error_rate <= 1");
  }
  if (m["jump_gauss"]) c.jump_gauss = num(path, m["jump_gauss"], "jump_gauss");
  if (c.noise_gauss < 0 || c.jump_rate < 0 || c.jump_rate > 1 || c.jump_gauss < 0)
    fail(path, m, where + ": noise_gauss, jump_gauss >= 0 and 0 <= jump_rate <= 1");
  if (m["format"]) {
    c.format = m["format"].as<std::string>();
    if (c.format != "ascii" && c.format != "binary")
      fail(path, m["format"], "format: ascii or binary");
  }
  if (m["rate_hz"]) {
    const double r = num(path, m["rate_hz"], "rate_hz");
    // In range before the cast: a double beyond int's range converts undefined (fuzz finding).
    if (!(r >= 1 && r <= 10000))
      fail(path, m["rate_hz"], where + ": rate_hz " + m["rate_hz"].Scalar() + " is not a rate");
    c.rate_hz = static_cast<int>(r);
    // The simulated device offers what the real one does.
    sensors::MagSettings want;
    want.model = c.model;
    want.format = c.format;
    want.rate_hz = c.rate_hz;
    const std::string why = r == std::floor(r) ? sensors::magnetometer_model(c.model).check(want)
                                               : "rate_hz: a whole number";
    if (!why.empty()) fail(path, m["rate_hz"], where + ": " + why);
  }
  if (m["baud"]) {
    const double baud = num(path, m["baud"], "baud");
    if (baud != 9600 && baud != 19200) fail(path, m["baud"], "baud: 9600 or 19200");
    c.baud = static_cast<int>(baud);
  }
}

}  // namespace

namespace {
SimConfig parse_sim_config_file(const std::string& path) {
  SimConfig c;
  c.file = path;
  const YAML::Node root = load_yaml_file(path);
  check_keys(path, root, "sim config", {"magnetometer", "units", "site", "turntable"});
  // The `magnetometer:` section is one unit, and every unit's defaults in a `units:` list.
  MagUnitConfig base;
  if (const auto m = root["magnetometer"]) {
    read_unit(path, m, "magnetometer", base);
    base.line = m.Mark().line + 1;
  }
  c.units = {base};
  if (const auto list = root["units"]) {
    if (!list.IsSequence() || list.size() == 0)
      fail(path, list, "units: expected a list of simulated magnetometers");
    c.units.clear();
    std::set<std::string> serials;
    for (const auto& u : list) {
      MagUnitConfig unit = base;
      read_unit(path, u, "units entry", unit);
      unit.line = u.Mark().line + 1;
      if (!u["serial_number"]) fail(path, u, "units entry: needs its serial_number");
      if (!serials.insert(unit.serial_number).second)
        fail(path, u["serial_number"],
             "units: serial number '" + unit.serial_number + "' twice (each unit's is its own)");
      if (!unit.bus.empty()) {
        // Units on one bus: each its own ID, all at the line's one baud rate.
        for (const auto& other : c.units) {
          if (other.bus != unit.bus) continue;
          if (other.device_id == unit.device_id)
            fail(path, u["device_id"],
                 "units: device_id " + std::to_string(unit.device_id) + " twice on bus '" +
                     unit.bus + "' (line " + std::to_string(other.line) + ")");
          if (other.baud != unit.baud)
            fail(path, u,
                 "units: bus '" + unit.bus + "' runs at one baud rate (line " +
                     std::to_string(other.line) + " has " + std::to_string(other.baud) + ")");
        }
      }
      c.units.push_back(unit);
    }
    if (c.units.size() > 8)
      fail(path, list, "units: " + std::to_string(c.units.size()) + " units; a fixture carries 8");
  }
  if (const auto s = root["site"]) {
    check_keys(
        path, s, "site",
        {"lat_deg", "lon_deg", "alt_m", "geoid_sep_m", "date", "vn_mps", "ve_mps", "vu_mps"});
    // A moving receiver (constant velocity from the site); the turntable's field model keeps the
    // site's field.
    if (s["vn_mps"]) c.site.vn_mps = num(path, s["vn_mps"], "vn_mps");
    if (s["ve_mps"]) c.site.ve_mps = num(path, s["ve_mps"], "ve_mps");
    if (s["vu_mps"]) c.site.vu_mps = num(path, s["vu_mps"], "vu_mps");
    if (s["lat_deg"]) c.site.lat_deg = num(path, s["lat_deg"], "lat_deg");
    if (s["lon_deg"]) c.site.lon_deg = num(path, s["lon_deg"], "lon_deg");
    if (s["alt_m"]) c.site.alt_msl_m = num(path, s["alt_m"], "alt_m");
    if (s["geoid_sep_m"]) c.site.geoid_sep_m = num(path, s["geoid_sep_m"], "geoid_sep_m");
    if (s["date"]) c.site.date = s["date"].as<std::string>();
    if (std::abs(c.site.lat_deg) > 90 || std::abs(c.site.lon_deg) > 180)
      fail(path, s, "site: latitude or longitude out of range");
    try {
      // The date within the magnetic model, as the run will need it.
      const analysis::ReferenceField wmm(app::magnetic_dir());
      const double year = analysis::fractional_year(c.site.date);
      if (year < wmm.min_year() || year > wmm.max_year())
        throw std::invalid_argument("outside " + wmm.model_name() + "'s validity");
    } catch (const std::invalid_argument& e) {
      fail(path, s["date"] ? s["date"] : s, "site date '" + c.site.date + "': " + e.what());
    }
  }
  if (const auto t = root["turntable"]) {
    check_keys(path, t, "turntable", {"roll", "pitch", "yaw"});
    const char* names[3] = {"roll", "pitch", "yaw"};
    for (int a = 0; a < 3; ++a) {
      const auto ax = t[names[a]];
      if (!ax) continue;
      check_keys(path, ax, names[a],
                 {"min_deg", "max_deg", "continuous", "max_rate_dps", "max_accel_dps2"});
      auto& l = c.table[a];
      if (ax["min_deg"]) l.min_deg = num(path, ax["min_deg"], "min_deg");
      if (ax["max_deg"]) l.max_deg = num(path, ax["max_deg"], "max_deg");
      if (ax["continuous"]) l.continuous = ax["continuous"].as<bool>();
      if (ax["max_rate_dps"]) l.max_rate_dps = num(path, ax["max_rate_dps"], "max_rate_dps");
      if (ax["max_accel_dps2"])
        l.max_accel_dps2 = num(path, ax["max_accel_dps2"], "max_accel_dps2");
      if (!(l.max_rate_dps > 0) || !(l.max_accel_dps2 > 0))
        fail(path, ax, std::string(names[a]) + ": max_rate_dps and max_accel_dps2 must be > 0");
      if (!l.continuous && !(l.min_deg < l.max_deg))
        fail(path, ax, std::string(names[a]) + ": min_deg must be below max_deg");
    }
  }
  return c;
}
}  // namespace

SimConfig load_sim_config(const std::string& path) {
  return yaml_errors_named(path, [&] { return parse_sim_config_file(path); });
}

turntable::TableLimits load_table_config(const std::string& path) {
  const YAML::Node root = load_yaml_file(path);
  if (!root || !root.IsMap() || !root["turntable"])
    throw ProfileError(
        path + ":1: a table config needs a 'turntable:' section with roll, pitch and yaw limits");
  for (const char* axis : {"roll", "pitch", "yaw"})
    if (!root["turntable"][axis])
      throw ProfileError(path + ":" + std::to_string(root["turntable"].Mark().line + 1) +
                         ": turntable: no '" + axis +
                         "' limits (every axis must be stated for real hardware)");
  return load_sim_config(path).table;
}

}  // namespace hilbench::bench
