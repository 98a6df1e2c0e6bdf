#include "hilbench/records/store.hpp"

#include <openssl/evp.h>

#include <algorithm>
#include <cstdio>
#include <ctime>
#include <map>
#include <random>
#include <regex>

#include <set>
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/core/outcome.hpp"
#include "hilbench/version.hpp"

namespace hilbench::records {

namespace {

using nlohmann::json;

// Schema 1, one text for both backends: only the record id's column differs ({ID}).
constexpr const char* kSchema1 = R"sql(
CREATE TABLE IF NOT EXISTS hilbench_schema (
  version INTEGER NOT NULL,
  applied_utc TEXT NOT NULL,
  code_version TEXT
);
CREATE TABLE IF NOT EXISTS units (
  serial TEXT PRIMARY KEY,
  first_seen_utc TEXT NOT NULL
);
CREATE TABLE runs (
  id {ID},
  run_uuid TEXT NOT NULL,
  run_dir TEXT NOT NULL,
  unit TEXT NOT NULL REFERENCES units(serial),
  station TEXT, operator TEXT,
  profile TEXT, profile_sha256 TEXT, code_version TEXT, seed TEXT, mode TEXT,
  start_utc TEXT, end_utc TEXT, simulated_seconds DOUBLE PRECISION,
  outcome TEXT NOT NULL, reason TEXT,
  UNIQUE (run_uuid, unit)
);
CREATE TABLE measurements (
  run_id BIGINT NOT NULL REFERENCES runs(id),
  name TEXT NOT NULL, value DOUBLE PRECISION, unit TEXT,
  low DOUBLE PRECISION, high DOUBLE PRECISION, marginal DOUBLE PRECISION, outcome TEXT,
  PRIMARY KEY (run_id, name)
);
CREATE TABLE calibrations (
  run_id BIGINT PRIMARY KEY REFERENCES runs(id),
  unit TEXT NOT NULL,
  method TEXT NOT NULL,
  accepted INTEGER NOT NULL,
  offset_x DOUBLE PRECISION, offset_y DOUBLE PRECISION, offset_z DOUBLE PRECISION,
  m11 DOUBLE PRECISION, m12 DOUBLE PRECISION, m13 DOUBLE PRECISION,
  m21 DOUBLE PRECISION, m22 DOUBLE PRECISION, m23 DOUBLE PRECISION,
  m31 DOUBLE PRECISION, m32 DOUBLE PRECISION, m33 DOUBLE PRECISION,
  field_gauss DOUBLE PRECISION, residual_rms_pct DOUBLE PRECISION,
  sphere_coverage DOUBLE PRECISION, condition_number DOUBLE PRECISION,
  document TEXT NOT NULL
);
CREATE INDEX runs_by_unit ON runs(unit, start_utc);
CREATE INDEX runs_by_start ON runs(start_utc);
CREATE INDEX measurements_by_name ON measurements(name);
CREATE INDEX calibrations_by_unit ON calibrations(unit);
)sql";

std::string schema_1(const Connection& c) {
  return std::regex_replace(std::string(kSchema1), std::regex(R"(\{ID\})"), c.id_column());
}

// 0 -> 1: run UUIDs (a run from before is named by its folder's path), the seed as text (seeds go
// to 2^64 - 1), run folders no longer unique (two stations may both have /data/runs/x), and the
// calibrations table. Every row is kept, with its id.
void migrate_0_to_1(Connection& c) {
  c.exec(
      "ALTER TABLE runs RENAME TO runs_v0; ALTER TABLE measurements RENAME TO measurements_v0;"
      " DROP INDEX IF EXISTS runs_by_unit");
  c.exec(schema_1(c));
  std::vector<std::vector<Value>> rows;
  c.query(
      "SELECT id, run_dir, unit, station, operator, profile, profile_sha256, code_version,"
      " CAST(seed AS TEXT), mode, start_utc, end_utc, simulated_seconds, outcome, reason"
      " FROM runs_v0 ORDER BY id",
      {}, [&](const Row& r) {
        std::vector<Value> v{r.integer(0), name_uuid(r.text(1))};
        for (int i = 1; i <= 14; ++i) {
          if (i == 12)
            v.push_back(maybe(r.maybe_real(i)));
          else
            v.push_back(r.null(i) ? Value{} : Value{r.text(i)});
        }
        rows.push_back(std::move(v));
      });
  for (const auto& v : rows)
    c.query(
        "INSERT INTO runs(id, run_uuid, run_dir, unit, station, operator, profile, profile_sha256,"
        " code_version, seed, mode, start_utc, end_utc, simulated_seconds, outcome, reason)"
        " VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9,$10,$11,$12,$13,$14,$15,$16)",
        v);
  c.exec(
      "INSERT INTO measurements(run_id, name, value, unit, low, high, marginal, outcome)"
      " SELECT run_id, name, value, unit, low, high, marginal, outcome FROM measurements_v0;"
      " DROP TABLE measurements_v0; DROP TABLE runs_v0");
}

void stamp(Connection& c, int version) {
  c.query("INSERT INTO hilbench_schema(version, applied_utc, code_version) VALUES ($1, $2, $3)",
          {int64_t{version}, core::utc_now(), std::string(kCodeVersion)});
}

// Brings the schema to kSchemaVersion; returns the version found. One transaction: a migration
// that fails leaves the database as it was.
int migrate(Connection& c) {
  int found = schema_version(c);
  if (found == kSchemaVersion) return found;
  if (found > kSchemaVersion)
    throw Error(c.where() + ": schema version " + std::to_string(found) +
                " is newer than this hilbench's (" + std::to_string(kSchemaVersion) +
                "): use the hilbench that wrote it or a newer one; nothing changed");
  c.begin_write();
  try {
    // Several stations opening a new server at once: one migrates, the others wait and see.
    if (c.kind() == "postgresql") c.exec("SELECT pg_advisory_xact_lock(7310211)");
    found = schema_version(c);
    if (found == -1) {
      c.exec(schema_1(c));
      stamp(c, 1);
    } else if (found == 0) {
      migrate_0_to_1(c);
      stamp(c, 1);
    }
    c.commit();
  } catch (...) {
    c.rollback();
    throw;
  }
  return found;
}

void sha256(const std::string& bytes, unsigned char* md) {
  unsigned int len = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), md, &len, EVP_sha256(), nullptr) != 1)
    throw Error("sha256 failed");
}

std::string format_uuid(const unsigned char* b) {
  char s[37];
  std::snprintf(s, sizeof s, "%02x%02x%02x%02x-%02x%02x-%02x%02x-%02x%02x-%02x%02x%02x%02x%02x%02x",
                b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10], b[11], b[12],
                b[13], b[14], b[15]);
  return s;
}

std::optional<double> opt(const json& j, const char* key) {
  if (j.contains(key) && j[key].is_number()) return j[key].get<double>();
  return std::nullopt;
}
json num(const std::optional<double>& v) {
  return v ? json(*v) : json(nullptr);
}
std::string s(const json& j, const char* key) {
  if (!j.contains(key) || j[key].is_null()) return "";
  return j[key].is_string() ? j[key].get<std::string>() : j[key].dump();
}

// Date filters as bytewise bounds on ISO times: `until` a date means the whole day ("T24" sorts
// after every time of that day and before the next).
std::string until_bound(const std::string& until) {
  return until.size() == 10 ? until + "T24" : until;
}

// The filter's seven conditions, their parameters numbered from $first.
constexpr int kFilterParams = 7;
std::string filter_sql(const Connection& c, const char* run, int first) {
  const std::string r = run, b = c.bytewise();
  const char* cond[] = {".unit = ",    ".station = ",       ".outcome = ",      ".mode = ",
                        ".profile = ", ".start_utc{B} >= ", ".start_utc{B} <= "};
  std::string sql;
  for (int k = 0; k < kFilterParams; ++k) {
    const std::string p = placeholder(static_cast<size_t>(first + k));
    std::string test = cond[k];
    if (const auto at = test.find("{B}"); at != std::string::npos) test.replace(at, 3, b);
    if (k) sql += " AND ";
    sql.append("(").append(p).append(" = '' OR ").append(r).append(test).append(p).append(")");
  }
  return sql;
}
void add_filter_params(std::vector<Value>& p, const Filter& f) {
  p.insert(p.end(), {f.unit, f.station, f.outcome, f.mode, f.profile, f.since,
                     f.until.empty() ? std::string() : until_bound(f.until)});
}

// Runs `head` + "(row),(row),..." + `tail` over the rows in statements of at most ~900
// parameters (both backends take that many). `list`: the rows are single values of one list
// ("IN ($1,$2,...)") instead of rows of a VALUES.
void insert_rows(Connection& c, const std::string& head,
                 const std::vector<std::vector<Value>>& rows, const std::string& tail,
                 const std::function<void(const Row&)>& each = {}, bool list = false) {
  if (rows.empty()) return;
  const size_t width = rows.front().size();
  const size_t per = std::max<size_t>(1, 900 / width);
  for (size_t at = 0; at < rows.size(); at += per) {
    std::string sql = head + (list ? "(" : "");
    std::vector<Value> p;
    for (size_t i = at; i < std::min(at + per, rows.size()); ++i) {
      if (i > at) sql += ",";
      if (!list) sql += "(";
      for (size_t k = 0; k < width; ++k) {
        p.push_back(rows[i][k]);
        if (k) sql += ",";
        sql += placeholder(p.size());
      }
      if (!list) sql += ")";
    }
    c.query(sql + (list ? ")" : "") + tail, p, each);
  }
}

std::string allowed_outcomes() {
  std::string list;
  for (const auto& o : outcomes()) list += (list.empty() ? "" : ", ") + o;
  return list;
}
}  // namespace

int schema_version(Connection& c) {
  if (c.has_table("hilbench_schema")) {
    const auto v = scalar(c, "SELECT MAX(version) FROM hilbench_schema");
    return v && !v->empty() ? std::stoi(*v) : 0;
  }
  return c.has_table("runs") ? 0 : -1;
}

std::string random_uuid() {
  std::random_device rd;
  unsigned char b[16];
  for (int i = 0; i < 16; i += 4) {
    const uint32_t w = rd();
    for (int k = 0; k < 4; ++k) b[i + k] = static_cast<unsigned char>(w >> (8 * k));
  }
  b[6] = static_cast<unsigned char>((b[6] & 0x0f) | 0x40);
  b[8] = static_cast<unsigned char>((b[8] & 0x3f) | 0x80);
  return format_uuid(b);
}

std::string name_uuid(const std::string& name) {
  unsigned char md[EVP_MAX_MD_SIZE];
  sha256("hilbench run folder:" + name, md);
  md[6] = static_cast<unsigned char>((md[6] & 0x0f) | 0x80);
  md[8] = static_cast<unsigned char>((md[8] & 0x3f) | 0x80);
  return format_uuid(md);
}

void check_filter(const Filter& f) {
  static const std::regex iso(R"((\d{4})-(\d{2})-(\d{2})(T(\d{2}):(\d{2})(:(\d{2}))?Z?)?)");
  for (const auto& [name, v] : {std::pair{"--since", &f.since}, std::pair{"--until", &f.until}}) {
    if (v->empty()) continue;
    std::smatch m;
    const auto bad = [&, name = name, v = v](const std::string& why) {
      return std::invalid_argument(std::string(name) + " '" + *v + "': " + why);
    };
    if (!std::regex_match(*v, m, iso))
      throw bad("not a UTC date (YYYY-MM-DD or YYYY-MM-DDTHH:MM:SSZ)");
    const int y = std::stoi(m[1]), mo = std::stoi(m[2]), d = std::stoi(m[3]);
    static constexpr int kDays[12] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    const bool leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
    if (mo < 1 || mo > 12) throw bad("no month " + std::to_string(mo));
    if (d < 1 || d > kDays[mo - 1] + (mo == 2 && leap))
      throw bad("no day " + std::to_string(d) + " in that month");
    if (m[4].matched &&
        (std::stoi(m[5]) > 23 || std::stoi(m[6]) > 59 || (m[8].matched && std::stoi(m[8]) > 60)))
      throw bad("not a time of day");
  }
  if (!f.outcome.empty() && !is_outcome(f.outcome))
    throw std::invalid_argument("--outcome '" + f.outcome +
                                "': not an outcome (allowed: " + allowed_outcomes() + ")");
  if (!f.mode.empty() && f.mode != "simulated" && f.mode != "hardware")
    throw std::invalid_argument("--mode '" + f.mode + "': allowed: simulated, hardware");
}

const std::vector<std::string>& outcomes() {
  static const std::vector<std::string> all(std::begin(core::kOutcomeNames),
                                            std::end(core::kOutcomeNames));
  return all;
}

bool is_outcome(const std::string& s) {
  return core::parse_outcome(s).has_value();
}

bool is_uuid(const std::string& s) {
  static const std::regex form("[0-9a-fA-F]{8}(-[0-9a-fA-F]{4}){3}-[0-9a-fA-F]{12}");
  return std::regex_match(s, form);
}

void check_record(const RunRecord& r, const std::string& where) {
  const auto bad = [&](const std::string& why) {
    return std::invalid_argument(where + ": " + why);
  };
  if (!is_uuid(r.run_uuid)) throw bad("run_uuid '" + r.run_uuid + "' is not a UUID");
  if (r.units.empty()) throw bad("a run record without units");
  static const std::set<std::string> measured = {"PASS", "MARGINAL", "FAIL", "UNCHECKED", ""};
  for (const auto& u : r.units) {
    if (!is_outcome(u.outcome))
      throw bad("unit " + u.unit + ": outcome '" + u.outcome +
                "' is not an outcome (allowed: " + allowed_outcomes() + ")");
    for (const auto& m : u.measurements)
      if (!measured.count(m.outcome))
        throw bad("unit " + u.unit + ": measurement " + m.name + ": outcome '" + m.outcome +
                  "' is not a measurement outcome");
  }
}

json to_json(const RunRecord& r) {
  json units = json::array();
  for (const auto& u : r.units) {
    json ms = json::array();
    for (const auto& m : u.measurements)
      ms.push_back({{"name", m.name},
                    {"unit", m.unit},
                    {"outcome", m.outcome},
                    {"value", num(m.value)},
                    {"low", num(m.low)},
                    {"high", num(m.high)},
                    {"marginal", num(m.marginal)}});
    json ju = {{"unit", u.unit},
               {"run_dir", u.run_dir},
               {"outcome", u.outcome},
               {"reason", u.reason},
               {"measurements", ms}};
    if (u.calibration) {
      const auto& c = *u.calibration;
      ju["calibration"] = {{"method", c.method},
                           {"accepted", c.accepted},
                           {"offset", c.offset},
                           {"matrix", c.matrix},
                           {"field_gauss", num(c.field_gauss)},
                           {"residual_rms_pct", num(c.residual_rms_pct)},
                           {"sphere_coverage", num(c.sphere_coverage)},
                           {"condition", num(c.condition)},
                           {"document", c.document}};
    }
    units.push_back(std::move(ju));
  }
  return {{"run_uuid", r.run_uuid},
          {"station", r.station},
          {"operator", r.operator_name},
          {"profile", r.profile},
          {"profile_sha256", r.profile_sha256},
          {"code_version", r.code_version},
          {"mode", r.mode},
          {"seed", r.seed},
          {"start_utc", r.start_utc},
          {"end_utc", r.end_utc},
          {"simulated_seconds", num(r.simulated_seconds)},
          {"units", units}};
}

RunRecord run_record_from_json(const json& j) {
  RunRecord r;
  r.run_uuid = s(j, "run_uuid");
  if (r.run_uuid.empty()) throw Error("a run record without run_uuid");
  r.station = s(j, "station");
  r.operator_name = s(j, "operator");
  r.profile = s(j, "profile");
  r.profile_sha256 = s(j, "profile_sha256");
  r.code_version = s(j, "code_version");
  r.mode = s(j, "mode");
  r.seed = s(j, "seed");
  r.start_utc = s(j, "start_utc");
  r.end_utc = s(j, "end_utc");
  r.simulated_seconds = opt(j, "simulated_seconds");
  for (const auto& ju : j.at("units")) {
    UnitRecord u{s(ju, "unit"), s(ju, "run_dir"), s(ju, "outcome"), s(ju, "reason"), {}, {}};
    for (const auto& m : ju.at("measurements"))
      u.measurements.push_back({s(m, "name"), s(m, "unit"), s(m, "outcome"), opt(m, "value"),
                                opt(m, "low"), opt(m, "high"), opt(m, "marginal")});
    if (ju.contains("calibration")) {
      const auto& jc = ju["calibration"];
      Calibration c;
      c.method = s(jc, "method");
      c.accepted = jc.value("accepted", false);
      c.offset = jc.at("offset").get<std::array<double, 3>>();
      c.matrix = jc.at("matrix").get<std::array<double, 9>>();
      c.field_gauss = opt(jc, "field_gauss");
      c.residual_rms_pct = opt(jc, "residual_rms_pct");
      c.sphere_coverage = opt(jc, "sphere_coverage");
      c.condition = opt(jc, "condition");
      c.document = jc.value("document", json::object());
      u.calibration = std::move(c);
    }
    r.units.push_back(std::move(u));
  }
  check_record(r, "record " + r.run_uuid);
  return r;
}

Store::Store(const std::string& where) : c_(connect(where)) {
  found_ = migrate(*c_);
}

Store::~Store() = default;

std::vector<std::vector<int64_t>> Store::put(const std::vector<RunRecord>& runs) {
  for (const auto& r : runs) check_record(r, "record " + r.run_uuid);  // nothing stored untrue
  Connection& c = *c_;
  std::vector<std::vector<int64_t>> ids(runs.size());
  c.begin_write();
  try {
    // A batch costs a few statements, not a few per run: one round trip to a server is worth
    // hundreds of rows (docs/records.md has the figures).
    std::set<std::string> stored;
    {
      std::vector<std::vector<Value>> keys;
      for (const auto& r : runs) keys.push_back({r.run_uuid});
      insert_rows(
          c, "SELECT run_uuid FROM runs WHERE run_uuid IN ", keys, "",
          [&](const Row& row) { stored.insert(row.text(0)); }, true);
    }
    std::vector<size_t> todo;  // runs not stored yet, each once
    for (size_t i = 0; i < runs.size(); ++i)
      if (stored.insert(runs[i].run_uuid).second) todo.push_back(i);
    std::vector<std::vector<Value>> units, rows;
    std::set<std::string> serials;
    for (size_t i : todo)
      for (const auto& u : runs[i].units) {
        if (serials.insert(u.unit).second) units.push_back({u.unit, runs[i].start_utc});
        const auto& r = runs[i];
        rows.push_back({r.run_uuid, u.run_dir, u.unit, r.station, r.operator_name, r.profile,
                        r.profile_sha256, r.code_version, r.seed, r.mode, r.start_utc, r.end_utc,
                        maybe(r.simulated_seconds), u.outcome, u.reason});
      }
    insert_rows(c, "INSERT INTO units(serial, first_seen_utc) VALUES ", units,
                " ON CONFLICT DO NOTHING");
    // Another process storing the same run at this moment: its rows stand, these are skipped.
    std::map<std::pair<std::string, std::string>, int64_t> run_id;
    insert_rows(c,
                "INSERT INTO runs(run_uuid, run_dir, unit, station, operator, profile,"
                " profile_sha256, code_version, seed, mode, start_utc, end_utc, simulated_seconds,"
                " outcome, reason) VALUES ",
                rows, " ON CONFLICT (run_uuid, unit) DO NOTHING RETURNING id, run_uuid, unit",
                [&](const Row& row) {
                  run_id[{row.text(1), row.text(2)}] = row.integer(0);
                });
    std::vector<std::vector<Value>> ms, cals;
    for (size_t i : todo)
      for (const auto& u : runs[i].units) {
        const auto id = run_id.find({runs[i].run_uuid, u.unit});
        if (id == run_id.end()) continue;
        ids[i].push_back(id->second);
        for (const auto& m : u.measurements)
          ms.push_back({id->second, m.name, maybe(m.value), m.unit, maybe(m.low), maybe(m.high),
                        maybe(m.marginal), m.outcome});
        if (!u.calibration) continue;
        const auto& k = *u.calibration;
        std::vector<Value> p{id->second, u.unit, k.method, int64_t{k.accepted ? 1 : 0}};
        for (double v : k.offset) p.emplace_back(v);
        for (double v : k.matrix) p.emplace_back(v);
        p.insert(p.end(), {maybe(k.field_gauss), maybe(k.residual_rms_pct),
                           maybe(k.sphere_coverage), maybe(k.condition), k.document.dump()});
        cals.push_back(std::move(p));
      }
    insert_rows(c,
                "INSERT INTO measurements(run_id, name, value, unit, low, high, marginal, outcome)"
                " VALUES ",
                ms, "");
    insert_rows(c,
                "INSERT INTO calibrations(run_id, unit, method, accepted, offset_x, offset_y,"
                " offset_z, m11, m12, m13, m21, m22, m23, m31, m32, m33, field_gauss,"
                " residual_rms_pct, sphere_coverage, condition_number, document) VALUES ",
                cals, "");
    c.commit();
  } catch (...) {
    c.rollback();
    throw;
  }
  return ids;
}

std::vector<HistoryRow> Store::history(const Filter& f) {
  check_filter(f);
  std::vector<HistoryRow> rows;
  const std::string b = c_->bytewise();
  std::vector<Value> p;
  add_filter_params(p, f);
  p.emplace_back(f.limit > 0 ? int64_t{f.limit} : int64_t{1} << 62);
  c_->query(
      "SELECT r.id, r.run_uuid, r.start_utc, r.unit, r.station, r.profile, r.outcome, r.reason,"
      " r.run_dir,"
      " (SELECT COUNT(*) FROM measurements m WHERE m.run_id = r.id),"
      " (SELECT COUNT(*) FROM measurements m WHERE m.run_id = r.id AND m.outcome = 'FAIL')"
      " FROM runs r WHERE " +
          filter_sql(*c_, "r", 1) + " ORDER BY r.start_utc" + b + " DESC, r.id DESC LIMIT " +
          placeholder(kFilterParams + 1),
      p, [&](const Row& r) {
        rows.push_back({r.integer(0), r.text(1), r.text(2), r.text(3), r.text(4), r.text(5),
                        r.text(6), r.text(7), r.text(8), static_cast<int>(r.integer(9)),
                        static_cast<int>(r.integer(10))});
      });
  return rows;
}

std::vector<std::string> Store::measurement_names() {
  std::vector<std::string> names;
  c_->query("SELECT name FROM measurements GROUP BY name ORDER BY name" + c_->bytewise(), {},
            [&](const Row& r) { names.push_back(r.text(0)); });
  return names;
}

void Store::each_value(const std::string& measurement, const Filter& f,
                       const std::function<void(const MeasuredValue&)>& each) {
  check_filter(f);
  const std::string b = c_->bytewise();
  std::vector<Value> p{measurement};
  add_filter_params(p, f);
  c_->query(
      "SELECT r.station, r.unit, r.start_utc, m.outcome, m.value, m.low, m.high, r.profile"
      " FROM measurements m JOIN runs r ON r.id = m.run_id"
      " WHERE m.name = $1 AND m.value IS NOT NULL AND " +
          filter_sql(*c_, "r", 2) + " ORDER BY r.start_utc" + b + ", r.id",
      p, [&](const Row& r) {
        each(MeasuredValue{r.text(0), r.text(1), r.text(2), r.text(3), r.real(4), r.maybe_real(5),
                           r.maybe_real(6), r.text(7)});
      });
}

std::optional<StoredCalibration> Store::latest_calibration(const std::string& unit) {
  std::optional<StoredCalibration> out;
  c_->query(
      "SELECT r.run_uuid, r.run_dir, r.station, r.start_utc, c.method, c.offset_x, c.offset_y,"
      " c.offset_z, c.m11, c.m12, c.m13, c.m21, c.m22, c.m23, c.m31, c.m32, c.m33,"
      " c.field_gauss, c.residual_rms_pct, c.sphere_coverage, c.condition_number, c.document"
      " FROM calibrations c JOIN runs r ON r.id = c.run_id WHERE c.unit = $1 AND c.accepted = 1"
      " ORDER BY r.start_utc" +
          c_->bytewise() + " DESC, r.id DESC LIMIT 1",
      {unit}, [&](const Row& r) {
        StoredCalibration s{unit, r.text(0), r.text(1), r.text(2), r.text(3), {}};
        auto& k = s.calibration;
        k.method = r.text(4);
        k.accepted = true;
        for (int i = 0; i < 3; ++i) k.offset[i] = r.real(5 + i);
        for (int i = 0; i < 9; ++i) k.matrix[i] = r.real(8 + i);
        k.field_gauss = r.maybe_real(17);
        k.residual_rms_pct = r.maybe_real(18);
        k.sphere_coverage = r.maybe_real(19);
        k.condition = r.maybe_real(20);
        k.document = json::parse(r.text(21), nullptr, false);
        out = std::move(s);
      });
  return out;
}

}  // namespace hilbench::records
