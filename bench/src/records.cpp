#include "hilbench/bench/records.hpp"

#include <sqlite3.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <thread>

#include "hilbench/core/io.hpp"

namespace hilbench::bench {

namespace {

constexpr const char* kSchema = R"sql(
PRAGMA journal_mode = WAL;
PRAGMA foreign_keys = ON;
CREATE TABLE IF NOT EXISTS units (
  serial TEXT PRIMARY KEY,
  first_seen_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
  id INTEGER PRIMARY KEY,
  run_dir TEXT NOT NULL UNIQUE,
  unit TEXT NOT NULL REFERENCES units(serial),
  station TEXT, operator TEXT,
  profile TEXT, profile_sha256 TEXT, code_version TEXT, seed INTEGER, mode TEXT,
  start_utc TEXT, end_utc TEXT, simulated_seconds REAL,
  outcome TEXT NOT NULL, reason TEXT
);
CREATE TABLE IF NOT EXISTS measurements (
  run_id INTEGER NOT NULL REFERENCES runs(id),
  name TEXT NOT NULL, value REAL, unit TEXT, low REAL, high REAL, marginal REAL, outcome TEXT,
  PRIMARY KEY (run_id, name)
);
CREATE INDEX IF NOT EXISTS runs_by_unit ON runs(unit, start_utc);
)sql";

std::atomic<int> g_stop_signals{0};  // signals so far: one during a wait ends that wait
constexpr double kLockWait_s = 300;

struct Db {
  sqlite3* db = nullptr;
  std::string path;
  std::chrono::steady_clock::time_point busy_since;
  double next_note_s = 0;
  int signals_at_start = 0;
  explicit Db(const std::string& p) : path(p) {
    if (sqlite3_open(p.c_str(), &db) != SQLITE_OK) fail("cannot open");
    sqlite3_busy_handler(db, &Db::on_busy, this);
  }
  // Another process writing (a second station, a tool) holds the lock: wait for it, saying so every
  // 10 s, for up to kLockWait_s; a stop signal gives up at once.
  static int on_busy(void* self, int attempt) {
    Db& d = *static_cast<Db*>(self);
    const auto now = std::chrono::steady_clock::now();
    if (attempt == 0) d.busy_since = now, d.next_note_s = 2, d.signals_at_start = g_stop_signals;
    const double waited_s = std::chrono::duration<double>(now - d.busy_since).count();
    if (g_stop_signals != d.signals_at_start || waited_s > kLockWait_s) return 0;
    if (waited_s >= d.next_note_s) {
      std::fprintf(stderr, "hilbench: %s is locked by another process: waiting (%.0f s of %.0f)\n",
                   d.path.c_str(), waited_s, kLockWait_s);
      d.next_note_s += 10;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    return 1;
  }
  ~Db() { sqlite3_close(db); }
  [[noreturn]] void fail(const std::string& what) const {
    throw std::runtime_error(path + ": " + what + ": " +
                             (db ? sqlite3_errmsg(db) : "out of memory"));
  }
  void exec(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
      const std::string e = err ? err : "?";
      sqlite3_free(err);
      throw std::runtime_error(path + ": " + e);
    }
  }
};

struct Stmt {
  sqlite3_stmt* s = nullptr;
  Stmt(Db& db, const char* sql) {
    if (sqlite3_prepare_v2(db.db, sql, -1, &s, nullptr) != SQLITE_OK) db.fail("prepare");
  }
  ~Stmt() { sqlite3_finalize(s); }
  void text(int i, const std::string& v) {
    sqlite3_bind_text(s, i, v.c_str(), -1, SQLITE_TRANSIENT);
  }
  void real(int i, const nlohmann::json& j, const char* key) {
    if (j.contains(key) && j[key].is_number())
      sqlite3_bind_double(s, i, j[key].get<double>());
    else
      sqlite3_bind_null(s, i);
  }
};

std::string str(const nlohmann::json& j, const char* key, const std::string& dflt = "") {
  if (!j.contains(key)) return dflt;
  return j[key].is_string() ? j[key].get<std::string>() : j[key].dump();
}

// What is about the host (times, host name) sits under "host" (older run folders: at the top).
std::string host_str(const nlohmann::json& man, const char* key) {
  if (man.contains("host") && man["host"].contains(key)) return str(man["host"], key);
  return str(man, key);
}

std::string xml(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&':
        o += "&amp;";
        break;
      case '<':
        o += "&lt;";
        break;
      case '>':
        o += "&gt;";
        break;
      case '"':
        o += "&quot;";
        break;
      default:
        o += c;
    }
  }
  return o;
}

}  // namespace

void stop_database_waits() noexcept {
  ++g_stop_signals;
}

int64_t record_run(const std::string& db_path, const std::string& run_dir,
                   const nlohmann::json& man, const nlohmann::json& res) {
  Db db(db_path);
  db.exec(kSchema);
  db.exec("BEGIN IMMEDIATE");
  try {
    const std::string unit = str(man, "unit", "unknown");
    {
      Stmt u(db, "INSERT OR IGNORE INTO units(serial, first_seen_utc) VALUES (?, ?)");
      u.text(1, unit);
      u.text(2, host_str(man, "start_utc"));
      if (sqlite3_step(u.s) != SQLITE_DONE) db.fail("insert unit");
    }
    Stmt r(db,
           "INSERT INTO runs(run_dir, unit, station, operator, profile, profile_sha256, "
           "code_version, seed, mode,"
           " start_utc, end_utc, simulated_seconds, outcome, reason) VALUES "
           "(?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
    const nlohmann::json prof = man.value("profile", nlohmann::json::object());
    r.text(1, run_dir);
    r.text(2, unit);
    r.text(3, str(man, "station"));
    r.text(4, str(man, "operator"));
    r.text(5, str(prof, "name"));
    r.text(6, str(prof, "sha256"));
    r.text(7, str(man, "code_version"));
    sqlite3_bind_int64(r.s, 8, man.value("seed", int64_t{0}));
    r.text(9, str(man, "mode"));
    r.text(10, host_str(man, "start_utc"));
    r.text(11, host_str(man, "end_utc"));
    r.real(12, man, "simulated_seconds");
    r.text(13, str(man, "outcome"));
    r.text(14, str(man, "reason"));
    if (sqlite3_step(r.s) != SQLITE_DONE) db.fail("insert run");
    const int64_t id = sqlite3_last_insert_rowid(db.db);
    Stmt m(db,
           "INSERT INTO measurements(run_id, name, value, unit, low, high, marginal, outcome) "
           "VALUES (?,?,?,?,?,?,?,?)");
    for (const auto& x : res.value("measurements", nlohmann::json::array())) {
      sqlite3_reset(m.s);
      sqlite3_bind_int64(m.s, 1, id);
      m.text(2, str(x, "name"));
      m.real(3, x, "value");
      m.text(4, str(x, "unit"));
      m.real(5, x, "low");
      m.real(6, x, "high");
      m.real(7, x, "marginal");
      m.text(8, str(x, "outcome"));
      if (sqlite3_step(m.s) != SQLITE_DONE) db.fail("insert measurement");
    }
    db.exec("COMMIT");
    return id;
  } catch (...) {
    sqlite3_exec(db.db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::vector<HistoryRow> run_history(const std::string& db_path, const std::string& unit,
                                    int limit) {
  Db db(db_path);
  db.exec(kSchema);
  Stmt s(db,
         "SELECT r.id, r.start_utc, r.unit, r.station, r.profile, r.outcome, r.reason, r.run_dir,"
         " (SELECT COUNT(*) FROM measurements m WHERE m.run_id = r.id),"
         " (SELECT COUNT(*) FROM measurements m WHERE m.run_id = r.id AND m.outcome = 'FAIL')"
         " FROM runs r WHERE (?1 = '' OR r.unit = ?1) ORDER BY r.id DESC LIMIT ?2");
  s.text(1, unit);
  sqlite3_bind_int(s.s, 2, limit);
  std::vector<HistoryRow> rows;
  auto col = [&](int i) {
    const auto* t = sqlite3_column_text(s.s, i);
    return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
  };
  while (sqlite3_step(s.s) == SQLITE_ROW)
    rows.push_back({sqlite3_column_int64(s.s, 0), col(1), col(2), col(3), col(4), col(5), col(6),
                    col(7), sqlite3_column_int(s.s, 8), sqlite3_column_int(s.s, 9)});
  return rows;
}

void write_junit(const std::string& path, const nlohmann::json& man,
                 const std::vector<JunitSuite>& suites) {
  errno = 0;
  std::ofstream o(path);
  if (!o) throw core::io_error(path, "cannot write");
  const std::string base =
      "hilbench." + str(man.value("profile", nlohmann::json::object()), "name", "run");
  o << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n";
  for (const auto& su : suites) {
    const nlohmann::json& res = su.results;
    const auto meas = res.value("measurements", nlohmann::json::array());
    const std::string outcome = str(res, "verdict", str(man, "outcome"));
    const bool run_failed = outcome == "ERROR" || outcome == "ABORTED";
    int failures = 0;
    for (const auto& m : meas) failures += str(m, "outcome") == "FAIL";
    // One unit: the suite keeps the profile's name; several: each unit's serial beside it.
    const std::string suite = suites.size() == 1 ? base : base + "." + su.unit;
    int skipped = 0;
    for (const auto& m : meas) skipped += str(m, "outcome") == "UNCHECKED";
    // time: the bench's seconds of the run (the profile's motion, simulated or not). Measurements
    // are computed from the logged samples after it: their own time is the analysis's, ~0.
    const double bench_s = man.value("simulated_seconds", 0.0);
    char secs[32];
    std::snprintf(secs, sizeof secs, "%.3f", bench_s);
    o << "  <testsuite name=\"" << xml(suite) << "\" tests=\"" << meas.size() + (run_failed ? 1 : 0)
      << "\" failures=\"" << failures << "\" errors=\"" << (run_failed ? 1 : 0) << "\" skipped=\""
      << skipped << "\" time=\"" << secs << "\" timestamp=\"" << xml(host_str(man, "start_utc"))
      << "\" hostname=\"" << xml(str(man, "station")) << "\">\n"
      << "    <properties>\n";
    const nlohmann::json profile = man.value("profile", nlohmann::json::object());
    std::vector<std::pair<std::string, std::string>> props = {
        {"unit", su.unit},
        {"station", str(man, "station")},
        {"operator", str(man, "operator")},
        {"code_version", str(man, "code_version")},
        {"seed", str(man, "seed")},
        {"mode", str(man, "mode")},
        {"profile", str(profile, "name")},
        {"profile_file", str(profile, "file")},
        {"profile_sha256", str(profile, "sha256")},
        {"start_utc", host_str(man, "start_utc")},
        {"end_utc", host_str(man, "end_utc")},
        {"bench_seconds", secs},
        {"verdict", outcome},
        {"reason", str(res, "reason", str(man, "reason"))}};
    for (const auto& [k, v] : props)
      o << "      <property name=\"" << k << "\" value=\"" << xml(v) << "\"/>\n";
    o << "    </properties>\n";
    if (run_failed)
      o << "    <testcase classname=\"" << xml(suite) << "\" name=\"run\" time=\"" << secs
        << "\">\n      <error message=\""
        << xml(outcome + ": " + str(res, "reason", str(man, "reason")))
        << "\"/>\n    </testcase>\n";
    for (const auto& m : meas) {
      o << "    <testcase classname=\"" << xml(suite) << "\" name=\"" << xml(str(m, "name"))
        << "\" time=\"0\">\n";
      const std::string outcome_m = str(m, "outcome");
      const std::string value = str(m, "value") + " " + str(m, "unit");
      if (outcome_m == "FAIL")
        o << "      <failure message=\""
          << xml(str(m, "name") + " = " + value + ", limit " + str(m, "limit")) << "\"/>\n";
      else if (outcome_m == "UNCHECKED")
        o << "      <skipped message=\"no limit in the profile\"/>\n";
      o << "      <system-out>" << xml(value + " (" + outcome_m + ")")
        << "</system-out>\n    </testcase>\n";
    }
    o << "  </testsuite>\n";
  }
  o << "</testsuites>\n";
  o.close();
  if (!o) throw core::io_error(path, "write failed");
}

}  // namespace hilbench::bench
