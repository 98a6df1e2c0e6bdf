#include "hilbench/bench/records.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "hilbench/bench/names.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/core/outcome.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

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

std::optional<double> number(const nlohmann::json& j, const char* key) {
  if (j.is_object() && j.contains(key) && j[key].is_number()) return j[key].get<double>();
  return std::nullopt;
}

// The unit's calibration as calibration.json has it (absent: no calibration was made).
std::optional<records::Calibration> calibration_of(const fs::path& dir) {
  const fs::path file = dir / "calibration.json";
  if (!fs::exists(file)) return std::nullopt;
  std::ifstream in(file);
  const auto j = nlohmann::json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.contains("offset") || !j.contains("matrix")) return std::nullopt;
  records::Calibration c;
  c.method = str(j, "method");
  c.accepted = j.value("pass", false);
  for (int i = 0; i < 3; ++i) c.offset[i] = j["offset"][i].get<double>();
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) c.matrix[3 * r + k] = j["matrix"][r][k].get<double>();
  c.field_gauss = number(j, "field_magnitude");
  c.residual_rms_pct = number(j, "residual_rms_pct");
  c.condition = number(j, "condition");
  if (j.contains("quality") && j["quality"].contains("sphere_coverage"))
    c.sphere_coverage = number(j["quality"]["sphere_coverage"], "value");
  c.document = j;
  return c;
}

std::string file_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw Error(p.string() + ": " + std::strerror(errno));
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The files a folder's record is read from, relative to the folder, in a fixed order.
std::vector<std::string> record_files(const fs::path& dir, const nlohmann::json& man) {
  std::vector<std::string> files;
  const auto add = [&](const fs::path& rel) {
    const std::string r = rel.lexically_normal().generic_string();
    if (fs::exists(dir / r) && std::find(files.begin(), files.end(), r) == files.end())
      files.push_back(r);
  };
  add("results.json");
  add("calibration.json");
  for (const auto& u : man.value("units", nlohmann::json::array())) {
    const fs::path ud = u.is_object() ? unit_dir_of_manifest(str(u, "dir", ".")) : ".";
    add(ud / "results.json");
    add(ud / "calibration.json");
  }
  return files;
}

std::string manifest_digest(nlohmann::json man) {
  man.erase("record_sha256");
  return sha256_hex(man.dump());
}

// Refuses a folder whose record files or manifest are not what its run wrote.
void verify_seal(const fs::path& dir, const nlohmann::json& man) {
  const std::string where = dir.string();
  if (!man.contains("record_sha256") || !man["record_sha256"].is_object())
    throw Error(where +
                ": manifest.json has no record_sha256 (not written by a finished run "
                "of this version); `hilbench analyze` re-derives the folder");
  const auto& seal = man["record_sha256"];
  if (str(seal, "manifest.json") != manifest_digest(man))
    throw Error(where +
                ": manifest.json was changed after the run (its SHA-256 "
                "differs from record_sha256); not stored");
  const auto files = seal.value("files", nlohmann::json::object());
  for (const auto& f : record_files(dir, man))
    if (!files.contains(f))
      throw Error(where + ": " + f + " was not there when the run ended; not stored");
  for (const auto& [f, sha] : files.items()) {
    if (!fs::exists(dir / f)) throw Error(where + ": " + f + " is missing; not stored");
    if (!sha.is_string() || sha.get<std::string>() != sha256_hex(file_bytes(dir / f)))
      throw Error(where + ": " + f +
                  " was changed after the run (its SHA-256 differs from the "
                  "manifest's record_sha256); not stored");
  }
}

}  // namespace

void seal_manifest(const std::string& run_dir, nlohmann::json& man) {
  const fs::path dir(run_dir);
  nlohmann::json files = nlohmann::json::object();
  for (const auto& f : record_files(dir, man)) files[f] = sha256_hex(file_bytes(dir / f));
  man.erase("record_sha256");
  const std::string own = manifest_digest(man);
  man["record_sha256"] = {{"files", files}, {"manifest.json", own}};
}

records::RunRecord run_record(const nlohmann::json& man, const std::vector<RecordedUnit>& units) {
  records::RunRecord r;
  // A folder from before run UUIDs is known by its path (the same UUID every time it is sent).
  r.run_uuid = str(man, "run_uuid");
  if (r.run_uuid.empty())
    r.run_uuid = records::name_uuid(units.empty() ? std::string("?") : units.front().dir);
  const nlohmann::json prof = man.value("profile", nlohmann::json::object());
  r.station = str(man, "station");
  r.operator_name = str(man, "operator");
  r.profile = str(prof, "name");
  r.profile_sha256 = str(prof, "sha256");
  r.code_version = str(man, "code_version");
  r.mode = str(man, "mode");
  r.seed = str(man, "seed");
  r.start_utc = host_str(man, "start_utc");
  r.end_utc = host_str(man, "end_utc");
  r.simulated_seconds = number(man, "simulated_seconds");
  for (const auto& u : units) {
    records::UnitRecord ur{u.unit,
                           u.dir,
                           u.outcome.empty() ? str(man, "outcome") : u.outcome,
                           u.outcome.empty() ? str(man, "reason") : u.reason,
                           {},
                           {}};
    for (const auto& x : u.results.value("measurements", nlohmann::json::array()))
      ur.measurements.push_back({str(x, "name"), str(x, "unit"), str(x, "outcome"),
                                 number(x, "value"), number(x, "low"), number(x, "high"),
                                 number(x, "marginal")});
    ur.calibration = calibration_of(u.dir);
    r.units.push_back(std::move(ur));
  }
  return r;
}

namespace {
records::RunRecord record_of_folder(const std::string& run_dir);
}  // namespace

records::RunRecord run_record_of_folder(const std::string& run_dir) {
  try {
    return record_of_folder(run_dir);
  } catch (const nlohmann::json::exception& e) {  // a field of the wrong type, with its path
    throw Error((fs::path(run_dir) / "manifest.json").string() + ": " + e.what());
  }
}

namespace {
records::RunRecord record_of_folder(const std::string& run_dir) {
  const fs::path dir = fs::absolute(run_dir).lexically_normal();
  const nlohmann::json man = load_json_file((dir / "manifest.json").string());
  if (man.value("outcome", "") == "RUNNING")
    throw Error(run_dir +
                ": the run has not ended (a killed run: `hilbench analyze` recovers "
                "and records it)");
  const std::string outcome = str(man, "outcome");
  if (!records::is_outcome(outcome))
    throw Error(run_dir + ": manifest.json: outcome '" + outcome +
                "' is not an outcome (PASS, MARGINAL, FAIL, ERROR, ABORTED, "
                "INTERRUPTED); not stored");
  if (!records::is_uuid(str(man, "run_uuid")))
    throw Error(run_dir + ": manifest.json: run_uuid '" + str(man, "run_uuid") +
                "' is not a UUID; not stored");
  verify_seal(dir, man);
  const auto list = man.value("units", nlohmann::json::array());
  std::vector<RecordedUnit> units;
  if (list.size() <= 1) {
    const std::string serial = list.empty() ? "unknown" : str(list[0], "serial", "unknown");
    units.push_back({str(man, "unit", serial) == "unknown" ? serial : str(man, "unit"),
                     dir.string(), "", "", load_json_file((dir / "results.json").string())});
  } else {
    for (const auto& u : list) {
      const fs::path ud = (dir / unit_dir_of_manifest(str(u, "dir", "."))).lexically_normal();
      auto res = load_json_file((ud / "results.json").string());
      units.push_back({str(u, "serial"), ud.string(), str(res, "verdict", str(man, "outcome")),
                       str(res, "reason"), std::move(res)});
    }
  }
  auto r = run_record(man, units);
  records::check_record(r, run_dir);
  return r;
}
}  // namespace

int64_t record_run(const std::string& db_path, const std::string& run_dir,
                   const nlohmann::json& man, const nlohmann::json& res) {
  records::Store store(db_path);
  const auto ids =
      store.put({run_record(man, {{str(man, "unit", "unknown"), run_dir, "", "", res}})});
  return ids.front().empty() ? 0 : ids.front().front();
}

std::vector<HistoryRow> run_history(const std::string& db_path, const std::string& unit,
                                    int limit) {
  records::Store store(db_path);
  records::Filter f;
  f.unit = unit;
  f.limit = limit;
  return store.history(f);
}

namespace {

// A value as results.json holds it, with its unit: "0.61 %" (a number to four significant digits).
std::string value_text(const nlohmann::json& m) {
  std::string v = str(m, "value");
  if (m.contains("value") && m["value"].is_number()) {
    char b[32];
    std::snprintf(b, sizeof b, "%.4g", m["value"].get<double>());
    v = b;
  }
  const std::string unit = str(m, "unit");
  return unit.empty() ? v : v + " " + unit;
}

// One <testcase>: its name, time, and at most one of skipped, error or failure (in the schema's
// order), then what it measured.
struct Case {
  explicit Case(std::string n, std::string t = "0.000") : name(std::move(n)), time(std::move(t)) {}
  std::string name, time;
  std::string skipped, error_type, error, failure_type, failure, out;
};

}  // namespace

void write_junit(const std::string& path, const nlohmann::json& man,
                 const std::vector<JunitSuite>& suites) {
  std::ostringstream o;
  const std::string base =
      "hilbench." + str(man.value("profile", nlohmann::json::object()), "name", "run");
  // time: the bench's seconds of the run (the profile's motion, simulated or not). Measurements
  // are computed from the logged samples after it: their own time is the analysis's, ~0.
  const double bench_s = man.value("simulated_seconds", 0.0);
  char secs[32];
  std::snprintf(secs, sizeof secs, "%.3f", bench_s);
  o << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n";
  for (const auto& su : suites) {
    const nlohmann::json& res = su.results;
    const std::string outcome = str(res, "verdict", str(man, "outcome"));
    const auto ended = core::parse_outcome(outcome);  // none: a word of no vocabulary, an error
    const std::string reason = str(res, "reason", str(man, "reason"));
    std::vector<Case> cases;
    // The run as a whole: it did not finish (ERROR, ABORTED, INTERRUPTED) is an error, whatever
    // was measured before.
    {
      Case run("run", secs);
      if (!ended || !core::judged(*ended))
        run.error_type = outcome, run.error = outcome + ": " + reason;
      else
        run.out = outcome + ": " + reason;
      cases.push_back(run);
    }
    bool failed = false;
    std::vector<std::pair<std::string, std::string>> unchecked;
    for (const auto& m : res.value("measurements", nlohmann::json::array())) {
      const std::string name = str(m, "name"), outcome_m = str(m, "outcome");
      if (outcome_m == "UNCHECKED") {  // no limit: reported, not a test
        unchecked.push_back({"measurement." + name, value_text(m)});
        continue;
      }
      Case c(name);
      const std::string said = name + " = " + value_text(m) + ", limit " + str(m, "limit");
      if (outcome_m == "FAIL") {
        c.failure_type = "limit";
        c.failure = said;
        failed = true;
      } else {
        c.out = said + " (" + outcome_m + ")";
      }
      cases.push_back(c);
    }
    const nlohmann::json cal = res.value("calibration", nlohmann::json::object());
    for (const auto& g : cal.value("gates", nlohmann::json::array())) {
      Case c("gate." + str(g, "name"));
      const std::string said = "calibration gate " + str(g, "name") + ": " + value_text(g) + " " +
                               str(g, "rule") + " " + str(g, "limit") + " (" + str(cal, "best") +
                               " fit)";
      if (g.value("pass", true))
        c.out = said + " (PASS)";
      else if (g.value("informational", false))
        c.skipped = "informational gate failed: " + said;
      else
        c.failure_type = "calibration gate", c.failure = said, failed = true;
      cases.push_back(c);
    }
    for (const auto& u : res.value("unmatched_limits", nlohmann::json::array())) {
      Case c("limit." + str(u, "name"));
      c.error_type = "profile";
      c.error = str(u, "message");
      cases.push_back(c);
    }
    for (const auto& u : res.value("limits_not_applied", nlohmann::json::array())) {
      Case c(str(u, "name"));
      c.skipped = str(u, "where") + ": limit " + str(u, "limit") + " " + str(u, "why");
      cases.push_back(c);
    }
    // A FAIL no test case above carries (a reason from elsewhere): the verdict itself fails.
    if (ended == core::Outcome::kFail && !failed &&
        res.value("unmatched_limits", nlohmann::json::array()).empty()) {
      Case c("verdict");
      c.failure_type = "verdict";
      c.failure = reason;
      cases.push_back(c);
    }
    int failures = 0, errors = 0, skipped = 0;
    for (const auto& c : cases)
      failures += !c.failure.empty(), errors += !c.error.empty(), skipped += !c.skipped.empty();
    // One unit: the suite keeps the profile's name; several: each unit's serial beside it.
    const std::string suite = suites.size() == 1 ? base : base + "." + su.unit;
    o << "  <testsuite name=\"" << xml(suite) << "\" tests=\"" << cases.size() << "\" failures=\""
      << failures << "\" errors=\"" << errors << "\" skipped=\"" << skipped << "\" time=\"" << secs
      << "\" timestamp=\"" << xml(host_str(man, "start_utc")) << "\" hostname=\""
      << xml(str(man, "station")) << "\">\n"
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
        {"reason", reason}};
    props.insert(props.end(), unchecked.begin(), unchecked.end());
    for (const auto& [k, v] : props)
      o << "      <property name=\"" << xml(k) << "\" value=\"" << xml(v) << "\"/>\n";
    o << "    </properties>\n";
    for (const auto& c : cases) {
      o << "    <testcase classname=\"" << xml(suite) << "\" name=\"" << xml(c.name) << "\" time=\""
        << c.time << "\">\n";
      if (!c.skipped.empty()) o << "      <skipped>" << xml(c.skipped) << "</skipped>\n";
      if (!c.error.empty())
        o << "      <error type=\"" << xml(c.error_type) << "\" message=\"" << xml(c.error) << "\">"
          << xml(c.error) << "</error>\n";
      if (!c.failure.empty())
        o << "      <failure type=\"" << xml(c.failure_type) << "\" message=\"" << xml(c.failure)
          << "\">" << xml(c.failure) << "</failure>\n";
      if (!c.out.empty()) o << "      <system-out>" << xml(c.out) << "</system-out>\n";
      o << "    </testcase>\n";
    }
    o << "  </testsuite>\n";
  }
  o << "</testsuites>\n";
  // Whole or not at all: a JUnit reader must never find half a document, nor an empty one.
  core::write_file(path, o.str());
}

}  // namespace hilbench::bench
