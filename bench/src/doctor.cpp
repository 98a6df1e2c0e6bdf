#include "hilbench/bench/doctor.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>

#include "hilbench/app/lock.hpp"
#include "hilbench/bench/names.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/bench/station_file.hpp"
#include "hilbench/core/clock.hpp"
#include "hilbench/records/outbox.hpp"
#include "hilbench/records/store.hpp"
#include "hilbench/sensors/devices.hpp"
#include "hilbench/turntable/client.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

class Checks {
 public:
  void ok(const std::string& name, const std::string& found) { add(name, "ok", found, ""); }
  void warn(const std::string& name, const std::string& found, const std::string& todo) {
    add(name, "warn", found, todo);
  }
  void fail(const std::string& name, const std::string& found, const std::string& todo) {
    add(name, "fail", found, todo);
  }
  std::vector<DoctorCheck> all;

 private:
  void add(const std::string& name, const char* status, const std::string& found,
           const std::string& todo) {
    all.push_back({name, status, found, todo});
  }
};

// The stable name of a serial port: the /dev/serial/by-id link that points at it, if any.
std::string by_id_name(const std::string& device) {
  std::error_code ec;
  const fs::path real = fs::canonical(device, ec);
  if (ec) return "";
  for (const auto& e : fs::directory_iterator("/dev/serial/by-id", ec))
    if (fs::canonical(e.path(), ec) == real) return e.path().string();
  return "";
}

// A serial port there, a character device, openable: true when the device checks may go on.
bool check_port(Checks& c, const std::string& device) {
  const std::string name = "port " + device;
  struct stat st {};
  if (::stat(device.c_str(), &st) != 0) {
    c.fail(name, std::string("not there (") + std::strerror(errno) + ")",
           "plug the adapter in, or name the port it has (ls -l /dev/serial/by-id/) in the "
           "station file");
    return false;
  }
  if (!S_ISCHR(st.st_mode)) {
    c.fail(name, "not a character device", "name the serial port itself in the station file");
    return false;
  }
  const int fd = ::open(device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int e = errno;
    c.fail(name, std::string("cannot open: ") + std::strerror(e),
           e == EACCES ? "add this user to the dialout group (sudo adduser $USER dialout), then "
                         "log in again"
                       : "check the adapter and its cable");
    return false;
  }
  ::close(fd);
  const std::string stable = by_id_name(device);
  if (!stable.empty() && device.rfind("/dev/serial/", 0) != 0)
    c.warn(name,
           "opens; its name can change at the next boot (ttyUSB numbers follow the order "
           "adapters are found)",
           "name it " + stable + " in the station file");
  else
    c.ok(name, "opens");
  return true;
}

// This host's lock on a device: held for the doctor's own checks (no run starts meanwhile).
bool take_lock(Checks& c, std::vector<app::DeviceLock>& locks, const std::string& key,
               const std::string& what) {
  try {
    locks.emplace_back(key, what);
    return true;
  } catch (const app::BusyError& e) {
    c.fail("lock " + what, e.what(),
           "wait for that run to end, or stop it (hilbench turntable stop); nothing was opened");
  } catch (const std::exception& e) {
    c.fail("lock " + what, e.what(), "make the lock folder writable (HILBENCH_LOCK_DIR)");
  }
  return false;
}

std::string limit_problem(const turntable::AxisLimits& ctl, const turntable::AxisLimits& file) {
  std::string p;
  auto add = [&](const std::string& s) { p += (p.empty() ? "" : "; ") + s; };
  char b[160];
  if (file.continuous && !ctl.continuous) {
    add("the station's table file says continuous, the controller has a window");
  } else if (!ctl.continuous) {
    if (file.min_deg < ctl.min_deg - 1e-9 || file.max_deg > ctl.max_deg + 1e-9) {
      std::snprintf(b, sizeof b,
                    "window [%.3f, %.3f] deg in the file, [%.3f, %.3f] deg on the controller",
                    file.min_deg, file.max_deg, ctl.min_deg, ctl.max_deg);
      add(b);
    }
  }
  if (file.max_rate_dps > ctl.max_rate_dps + 1e-9) {
    std::snprintf(b, sizeof b, "rate %.3f deg/s in the file, %.3f on the controller",
                  file.max_rate_dps, ctl.max_rate_dps);
    add(b);
  }
  if (file.max_accel_dps2 > ctl.max_accel_dps2 + 1e-9) {
    std::snprintf(b, sizeof b, "acceleration %.3f deg/s^2 in the file, %.3f on the controller",
                  file.max_accel_dps2, ctl.max_accel_dps2);
    add(b);
  }
  return p;
}

void check_turntable(Checks& c, const StationFile& st) {
  const std::string name = "turntable " + st.turntable_uri;
  std::unique_ptr<turntable::TurntableClient> t;
  try {
    t = turntable::make_turntable_client(st.turntable_uri);
    t->observe();  // reads only: a run that owns the table keeps it
    const auto s = t->poll();
    c.ok(name, std::string("answers; ") + (s.table.remote ? "remote" : "local") + " mode" +
                   (s.table.emergency_stop ? ", EMERGENCY STOP latched" : "") +
                   (s.table.owned ? ", controlled by another client" : ""));
    if (s.table.emergency_stop)
      c.fail("turntable emergency stop", "latched", "release the e-stop and reset the controller");
    for (int a = 0; a < turntable::kAxes; ++a)
      if (s.axes[a].faulted())
        c.fail(std::string("turntable axis ") + turntable::kAxisNames[a],
               std::string("fault: ") + turntable::fault_name(s.axes[a].fault),
               "clear it at the controller (hilbench turntable reset)");
  } catch (const std::exception& e) {
    c.fail(name, e.what(), "check the controller's power, cable and address in the station file");
    return;
  }
  // The controller's limits against the station's table file: a run is checked against the
  // controller's, so a file that promises more than the controller allows misleads validate.
  try {
    const auto file = load_table_config(st.table_config);
    std::string problems;
    for (int a = 0; a < turntable::kAxes; ++a)
      if (const auto p = limit_problem(t->limits()[a], file[a]); !p.empty())
        problems +=
            (problems.empty() ? "" : "; ") + std::string(turntable::kAxisNames[a]) + ": " + p;
    if (problems.empty())
      c.ok("turntable limits", "the controller allows at least what " + st.table_config + " says");
    else
      c.fail("turntable limits",
             "the controller is tighter than " + st.table_config + ": " + problems,
             "correct the table file to the controller's limits (hilbench turntable status "
             "shows them)");
  } catch (const std::exception& e) {
    c.fail("turntable limits", e.what(), "fix the table file the station file names");
  }
  // The watchdog: armed as a run arms it, read back, then off again. Nothing moves.
  try {
    t->connect(2.0);
    const auto s = t->poll();
    t->release();
    if (s.table.watchdog_timeout_s >= 0 && std::abs(s.table.watchdog_timeout_s - 2.0) > 0.01)
      c.fail("turntable watchdog",
             "armed at 2 s, reads back " + std::to_string(s.table.watchdog_timeout_s) + " s",
             "the controller does not keep the watchdog setting: check its firmware");
    else
      c.ok("turntable watchdog", s.table.watchdog_timeout_s < 0
                                     ? "armed and answered (this controller does not read it back)"
                                     : "armed at 2 s, read back, released");
  } catch (const std::exception& e) {
    c.fail("turntable watchdog", e.what(),
           "another client controls the table, or the controller refuses remote mode");
  }
}

void check_magnetometers(Checks& c, const StationFile& st, const DoctorOptions& o,
                         const std::vector<bool>& usable) {
  core::WallClock clock(1.0);
  const sensors::RawSink none = [](const uint8_t*, size_t, double) {};
  std::map<std::string, std::vector<size_t>> lines;  // shared lines: their units in order
  for (size_t i = 0; i < st.magnetometers.size(); ++i)
    if (st.magnetometers[i].port.device_id >= 0)
      lines[st.magnetometers[i].port.device].push_back(i);
  std::vector<std::string> serial(st.magnetometers.size());
  std::vector<bool> identified(st.magnetometers.size(), false);
  for (size_t i = 0; i < st.magnetometers.size(); ++i) {
    const auto& m = st.magnetometers[i];
    if (!usable[i] || m.port.device_id >= 0) continue;
    const std::string name = "magnetometer " + m.port.device;
    try {
      const auto& model = sensors::magnetometer_model(m.model);
      auto dev = model.open(m.port, clock, none);
      serial[i] = dev->identify();
      identified[i] = true;
      c.ok(name, model.display + " serial " + serial[i] + " (" + dev->describe() + ")");
      dev->release();
    } catch (const std::exception& e) {
      c.fail(name, e.what(), "check its power and cable, and the baud rate in the station file");
    }
  }
  for (const auto& [device, idx] : lines) {
    if (!usable[idx.front()]) continue;
    const auto& m0 = st.magnetometers[idx.front()];
    try {
      const auto& model = sensors::magnetometer_model(m0.model);
      std::vector<int> ids;
      std::vector<sensors::RawSink> sinks;
      for (size_t i : idx) ids.push_back(st.magnetometers[i].port.device_id), sinks.push_back(none);
      auto bus = model.open_bus(device, m0.port.baud, ids, clock, sinks);
      const auto got = bus->identify();
      for (size_t k = 0; k < idx.size() && k < got.size(); ++k) {
        serial[idx[k]] = got[k];
        identified[idx[k]] = true;
        c.ok("magnetometer " + device + " #" + std::to_string(ids[k]),
             model.display + " serial " + got[k] + " (" + bus->describe() + ")");
      }
      bus->release();
    } catch (const std::exception& e) {
      c.fail("magnetometers on " + device, e.what(),
             "check each unit's device ID, the line's termination and the baud rate");
    }
  }
  // What a run would refuse before moving (configure_sensors): a serial that cannot name a unit
  // in the records, or two units that cannot be told apart (two units with one serial, or one
  // adapter named twice by two paths).
  auto port_of = [&](size_t i) {
    const auto& p = st.magnetometers[i].port;
    return p.device_id >= 0 ? p.device + " #" + std::to_string(p.device_id) : p.device;
  };
  std::map<std::string, size_t> first_with;
  for (size_t i = 0; i < serial.size(); ++i) {
    if (!identified[i]) continue;
    if (const std::string why = serial_problem(serial[i]); !why.empty()) {
      c.fail("magnetometer " + port_of(i), "reports a serial number it cannot be known by: " + why,
             "a unit whose serial cannot be recorded cannot be tested: check the unit");
      continue;
    }
    const auto [it, first] = first_with.emplace(serial[i], i);
    if (!first)
      c.fail("magnetometers " + port_of(it->second) + " and " + port_of(i),
             "both report serial number " + serial[i] + ": two units cannot be told apart",
             "name each unit's port once in the station file (one adapter by two paths reads "
             "the same unit twice), or mount units with serial numbers of their own");
  }
  // The units expected on the bench (--unit, in the station file's order).
  for (size_t i = 0; i < o.units.size() && i < serial.size(); ++i) {
    if (!identified[i]) continue;
    const std::string where = st.magnetometers[i].port.device;
    if (serial[i] == o.units[i])
      c.ok("unit " + o.units[i], "on " + where);
    else
      c.fail("unit " + o.units[i], where + " reports serial " + serial[i],
             "mount " + o.units[i] + " there, or give the serial of the unit that is mounted");
  }
  if (o.units.size() > st.magnetometers.size())
    c.fail("units",
           std::to_string(o.units.size()) + " serials given, the station has " +
               std::to_string(st.magnetometers.size()) + " places",
           "give one --unit per magnetometer of the station file");
}

void check_gnss(Checks& c, const StationFile& st, double wait_s) {
  const std::string name = "receiver " + st.gnss_port;
  core::WallClock clock(1.0);
  try {
    const auto& model = sensors::gnss_model(st.gnss_model);
    auto g = model.open(st.gnss_port, st.gnss_baud, clock, [](const uint8_t*, size_t, double) {});
    sensors::GnssSettings settings;
    settings.model = st.gnss_model;
    std::vector<sensors::GnssFix> fixes;
    g->configure(settings, fixes);
    const double until = clock.now_s() + wait_s;
    auto good = [&] {
      return std::find_if(fixes.begin(), fixes.end(), [](const sensors::GnssFix& f) {
        // A date says the receiver knows the time, not only the time of day.
        return f.valid() && f.time_utc.size() >= 10 && f.time_utc[4] == '-';
      });
    };
    while (good() == fixes.end() && clock.now_s() < until)
      g->poll_until(clock.now_s() + 0.5, fixes);
    const auto f = good();
    std::string who = model.display;
    if (const std::string id = g->identity(); !id.empty()) who.append(" ").append(id);
    if (f == fixes.end())
      c.fail(name,
             who + ": " + std::to_string(fixes.size()) + " sentences, no fix with a date in " +
                 std::to_string(static_cast<int>(wait_s)) + " s",
             "give the antenna a view of the sky (a cold start takes up to a minute), check its "
             "cable");
    else {
      char b[200];
      std::snprintf(b, sizeof b, "%s: fix, %d satellites, HDOP %.1f, UTC %s", who.c_str(),
                    f->num_sats, f->hdop, f->time_utc.c_str());
      c.ok(name, b);
    }
    g->release();
  } catch (const std::exception& e) {
    c.fail(name, e.what(), "check its power and cable, and the baud rate in the station file");
  }
}

void check_records(Checks& c, const std::string& db) {
  if (db.empty()) return;
  const std::string where = records::target_name(db);
  if (!records::is_postgres_uri(db) && !fs::exists(db)) {
    // Not made yet: the first run makes it (and its folder), where this user may write.
    fs::path dir = fs::absolute(db).parent_path();
    while (!fs::exists(dir) && dir != dir.parent_path()) dir = dir.parent_path();
    if (::access(dir.c_str(), W_OK) == 0)
      c.ok("database " + where,
           "not made yet: the first run makes it (" + dir.string() + " is writable)");
    else
      c.fail("database " + where, "not there, and " + dir.string() + " is not writable",
             "give --db a place this user may write, or make the folder");
  } else
    try {
      records::Store s(db);
      c.ok("database " + where,
           "reachable, schema version " + std::to_string(records::kSchemaVersion));
    } catch (const std::exception& e) {
      c.fail("database " + where, e.what(),
             "start the database or fix --db / the station file's database:; runs keep their "
             "records in the outbox meanwhile");
    }
  const std::string box = records::outbox_dir();
  const auto [waiting, other] = records::outbox_depth(box, db);
  if (waiting > 0)
    c.fail("outbox " + box,
           std::to_string(waiting) + " record(s) of this database not in it" +
               (other ? " (and " + std::to_string(other) + " for others)" : ""),
           "hilbench sync --db '" + where + "' sends them (the records of a finished shift)");
  else
    c.ok("outbox " + box,
         other ? std::to_string(other) + " record(s) for other databases" : "empty");
}

void check_disk(Checks& c, const DoctorOptions& o, const StationFile& st) {
  double longest_s = 0;
  std::string longest;
  double mag_hz = 154;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(o.profiles_dir, ec)) {
    if (e.path().extension() != ".yaml") continue;
    try {
      const auto p = load_profile(e.path().string());
      if (p.nominal_duration_s() > longest_s)
        longest_s = p.nominal_duration_s(), longest = p.name, mag_hz = p.mag.rate_hz;
    } catch (const std::exception&) {
    }
  }
  // Per magnetometer sample ~190 bytes in the folder (raw bytes and their index, mag, truth and
  // filtered CSV rows), the table's 25 polls a second ~260 bytes each, measured on the shipped
  // profiles' folders; twice that for the report, re-analysis and a margin.
  const double units = std::max<double>(1, static_cast<double>(st.magnetometers.size()));
  const double need = 2 * longest_s * (units * mag_hz * 190 + 25 * 260);
  fs::path dir = fs::absolute(o.runs_dir);
  while (!fs::exists(dir) && dir.has_parent_path() && dir != dir.parent_path())
    dir = dir.parent_path();
  const auto space = fs::space(dir, ec);
  char b[240];
  if (ec) {
    c.fail("disk " + o.runs_dir, ec.message(), "make the runs folder's file system reachable");
    return;
  }
  std::snprintf(b, sizeof b, "%.1f GB free; the longest profile (%s, %.0f s) needs ~%.0f MB",
                static_cast<double>(space.available) / 1e9, longest.c_str(), longest_s, need / 1e6);
  if (static_cast<double>(space.available) < need)
    c.fail("disk " + o.runs_dir, b, "free space there, or give the runs another disk");
  else
    c.ok("disk " + o.runs_dir, b);
}

void check_display(Checks& c) {
  const char* d = std::getenv("DISPLAY");
  if (d && *d) return c.ok("display", std::string("DISPLAY=") + d + " for the report's plots");
  if (std::system("command -v xvfb-run >/dev/null 2>&1") == 0)
    return c.ok("display", "no DISPLAY; xvfb-run is there (./hilbench and the service use it)");
  c.fail("display", "no DISPLAY and no xvfb-run: the reports would have no plots",
         "install xvfb (sudo apt install xvfb), or run under an X session");
}

}  // namespace

std::vector<DoctorCheck> run_doctor(const DoctorOptions& o) {
  Checks c;
  StationFile st;
  try {
    st = load_station_file(o.station_config);
    c.ok("station file " + o.station_config,
         "station " + st.station + ": " + std::to_string(st.magnetometers.size()) +
             " magnetometer(s), turntable " + st.turntable_uri + ", receiver " + st.gnss_port);
  } catch (const std::exception& e) {
    c.fail("station file " + o.station_config, e.what(), "fix the station file");
    return c.all;
  }
  std::vector<app::DeviceLock> locks;
  const bool table_free = take_lock(c, locks, turntable_lock_key(st.turntable_uri),
                                    "the turntable " + st.turntable_uri);
  if (table_free) check_turntable(c, st);
  std::map<std::string, bool> port_ok;  // a shared line once
  std::vector<bool> usable;
  for (const auto& m : st.magnetometers) {
    auto it = port_ok.find(m.port.device);
    if (it == port_ok.end())
      it = port_ok
               .emplace(m.port.device,
                        take_lock(c, locks, "serial:" + app::device_key(m.port.device),
                                  "port " + m.port.device) &&
                            check_port(c, m.port.device))
               .first;
    usable.push_back(it->second);
  }
  check_magnetometers(c, st, o, usable);
  if (!st.gnss_port.empty() &&
      take_lock(c, locks, "serial:" + app::device_key(st.gnss_port), "port " + st.gnss_port) &&
      check_port(c, st.gnss_port))
    check_gnss(c, st, o.gnss_wait_s);
  check_records(c, o.db);
  check_disk(c, o, st);
  check_display(c);
  return c.all;
}

nlohmann::json doctor_json(const std::vector<DoctorCheck>& checks) {
  nlohmann::json a = nlohmann::json::array();
  bool ok = true;
  for (const auto& k : checks) {
    a.push_back({{"check", k.name}, {"status", k.status}, {"found", k.found}, {"todo", k.todo}});
    ok = ok && k.status != "fail";
  }
  return {{"ok", ok}, {"checks", a}};
}

}  // namespace hilbench::bench
