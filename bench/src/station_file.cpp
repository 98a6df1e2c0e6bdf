#include "hilbench/bench/station_file.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "hilbench/bench/profile.hpp"
#include "hilbench/core/serial.hpp"
#include "hilbench/turntable/uri.hpp"
#include "yaml_check.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

struct Reader : YamlChecker {
  // Names, ports and URIs: text that may not be empty.
  std::string text(const YAML::Node& n, const std::string& what) const {
    if (!n.IsScalar() || n.Scalar().empty()) fail(n, what + ": expected a name");
    return n.Scalar();
  }
  // A model's name, known to the sensors' model table (find throws naming the known ones).
  template <typename Find>
  std::string model(const YAML::Node& n, const std::string& what, Find find) const {
    const std::string name = text(n, what + " model");
    try {
      find(name);
    } catch (const std::invalid_argument& e) {
      fail(n, e.what());
    }
    return name;
  }
  int baud(const YAML::Node& n, const std::string& what) const {
    try {
      const int b = n.as<int>();
      core::baud_constant(b);
      return b;
    } catch (const std::exception&) {
      fail(n, what + ": '" + n.Scalar() + "' is not a serial baud rate");
    }
  }
};

}  // namespace

namespace {
StationFile parse_station_file(const std::string& path) {
  const Reader r{{path}};
  const YAML::Node root = load_yaml_file(path);
  if (!root || !root.IsMap()) throw ProfileError(path + ":1: a station file is a mapping");
  r.keys(root, "station file",
         {"station", "turntable", "table_config", "magnetometers", "gnss", "database", "typed_id"});
  StationFile s;
  s.file = fs::absolute(path).string();
  auto need = [&](const char* key) {
    if (!root[key]) r.fail(root, std::string("station file: missing '") + key + "'");
    return root[key];
  };
  s.station = r.text(need("station"), "station");
  s.turntable_uri = r.text(need("turntable"), "turntable");
  try {
    turntable::parse_turntable_uri(s.turntable_uri);
  } catch (const std::exception& e) {
    r.fail(root["turntable"], std::string("turntable: ") + e.what());
  }
  if (root["typed_id"]) {
    s.typed_id = r.text(root["typed_id"], "typed_id");
    if (s.typed_id != "serial" && s.typed_id != "fixture")
      r.fail(root["typed_id"], "typed_id: '" + s.typed_id + "' (allowed: serial, fixture)");
  }
  if (root["database"]) {  // a file relative to this one, or a postgresql:// URI
    const std::string db = r.text(root["database"], "database");
    s.database = db.rfind("postgres", 0) == 0 || fs::path(db).is_absolute()
                     ? db
                     : (fs::path(path).parent_path() / db).lexically_normal().string();
  }
  const fs::path table = r.text(need("table_config"), "table_config");
  s.table_config = (table.is_absolute() ? table : fs::path(path).parent_path() / table).string();
  if (!fs::exists(s.table_config))
    r.fail(root["table_config"], "table_config: " + s.table_config + ": no such file");
  const YAML::Node mags = need("magnetometers");
  if (!mags.IsSequence() || mags.size() == 0)
    r.fail(mags, "magnetometers: expected a list of 1 to 8 units");
  if (mags.size() > 8)
    r.fail(mags, "magnetometers: " + std::to_string(mags.size()) + " units; a fixture carries 8");
  std::set<std::string> ports;  // "device#id" (-1: a port of its own)
  std::map<std::string, int> bus_lines, bus_baud;
  for (const auto& m : mags) {
    r.keys(m, "magnetometer", {"port", "model", "baud", "bus", "device_id"});
    StationMagnetometer u;
    u.line = m.Mark().line + 1;
    if (m["model"]) u.model = r.model(m["model"], "magnetometer", sensors::magnetometer_model);
    if (m["device_id"]) {
      const double id = m["device_id"].as<double>(-1);
      if (!(id >= 0 && id <= 98) || id != std::floor(id))
        r.fail(m["device_id"], "device_id: a whole number from 0 to 98");
      u.port.device_id = static_cast<int>(id);
    }
    // A unit of its own on `port`, or one of several on an RS-485 line `bus` by its device_id.
    if (m["port"] && m["bus"]) r.fail(m, "magnetometer: a port of its own or a bus, not both");
    if (!m["port"] && !m["bus"]) r.fail(m, "magnetometer: missing 'port' (or 'bus')");
    if (m["bus"] && !m["device_id"]) r.fail(m["bus"], "bus: a unit on a bus needs its device_id");
    const YAML::Node where = m["port"] ? m["port"] : m["bus"];
    u.port.device = r.text(where, m["port"] ? "port" : "bus");
    if (m["baud"]) u.port.baud = r.baud(m["baud"], "baud");
    const std::string key = u.port.device + "#" + std::to_string(m["bus"] ? u.port.device_id : -1);
    if (!m["bus"] && bus_lines.count(u.port.device))
      r.fail(where, "port " + u.port.device + " is a bus's (line " +
                        std::to_string(bus_lines[u.port.device]) + ")");
    if (m["bus"]) {
      if (ports.count(u.port.device + "#-1"))
        r.fail(where, "bus " + u.port.device + " is a unit's own port");
      if (bus_baud.count(u.port.device) && bus_baud[u.port.device] != u.port.baud)
        r.fail(where, "bus " + u.port.device + " runs at one baud rate");
      bus_baud[u.port.device] = u.port.baud;
      bus_lines.emplace(u.port.device, u.line);
    }
    if (!ports.insert(key).second)
      r.fail(where, m["bus"] ? "device_id " + std::to_string(u.port.device_id) + " twice on bus " +
                                   u.port.device
                             : "port " + u.port.device + " listed twice (one unit a port)");
    s.magnetometers.push_back(u);
  }
  const YAML::Node g = need("gnss");
  r.keys(g, "gnss", {"port", "model", "baud"});
  if (!g["port"]) r.fail(g, "gnss: missing 'port'");
  s.gnss_port = r.text(g["port"], "gnss port");
  for (const auto& m : s.magnetometers)
    if (m.port.device == s.gnss_port)
      r.fail(g["port"], "port " + s.gnss_port + " is a magnetometer's");
  if (g["model"]) s.gnss_model = r.model(g["model"], "gnss", sensors::gnss_model);
  if (g["baud"]) s.gnss_baud = r.baud(g["baud"], "gnss baud");
  return s;
}
}  // namespace

StationFile load_station_file(const std::string& path) {
  return yaml_errors_named(path, [&] { return parse_station_file(path); });
}

}  // namespace hilbench::bench
