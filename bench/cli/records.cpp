// The production record from the command line: history, stats, sync and calibration, on SQLite or
// PostgreSQL alike (records module, docs/records.md).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <iostream>

#include "command.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/report.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/records/outbox.hpp"
#include "hilbench/records/stats.hpp"
#include "hilbench/sensors/hmr2300r.hpp"

namespace hilbench::cli {

namespace {

using nlohmann::json;

// A database to read: a file that is not there is said so (and not created).
std::unique_ptr<records::Store> open_store(const std::string& db) {
  if (!records::is_postgres_uri(db) && !fs::exists(db))
    throw Error(db + ": no results database (no run recorded there yet; --db names " + "another)");
  return std::make_unique<records::Store>(db);
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string num(const std::optional<double>& v, const char* fmt = "%.6g") {
  if (!v || !std::isfinite(*v)) return "";
  char b[40];
  std::snprintf(b, sizeof b, fmt, *v);
  return b;
}

// Seconds since 1970 of a stored start_utc ("2026-12-20T14:59:42Z"); 0 when unreadable.
double utc_seconds(const std::string& iso) {
  std::tm t{};
  if (!strptime(iso.c_str(), "%Y-%m-%dT%H:%M:%S", &t)) return 0;
  return static_cast<double>(timegm(&t));
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

void add_station_option(CLI::App& sub, std::string& file) {
  sub.add_option("--station-config", file, "A station file: its 'database' is the default")
      ->check(CLI::ExistingFile);
}

// A command on the results database: --db and --format (the first of `formats` the default).
class RecordsCommand : public Command {
 public:
  RecordsCommand(CLI::App& app, const std::string& name, const std::string& description,
                 std::vector<std::string> formats)
      : Command(app, name, description), formats_(std::move(formats)) {
    std::string list;
    for (const auto& f : formats_) list += (list.empty() ? "" : ", ") + f;
    sub_.add_option("--format", format_, list)->default_val(formats_.front());
    db_ = add_db_option(sub_, db_path_, false);
    add_station_option(sub_, station_file_);
  }

 protected:
  // The database, checked --format first.
  std::unique_ptr<records::Store> open(bool simulated = false) {
    if (std::find(formats_.begin(), formats_.end(), format_) == formats_.end()) {
      std::string list;
      for (const auto& f : formats_) list += (list.empty() ? "" : ", ") + f;
      throw Error("--format " + format_ + ": one of " + list);
    }
    return open_store(resolve_db(db_, db_path_, station_file_, simulated));
  }
  std::string format_;

 private:
  std::vector<std::string> formats_;
  std::string db_path_, station_file_;
  CLI::Option* db_ = nullptr;
};

void add_filter_options(CLI::App& sub, records::Filter& f) {
  sub.add_option("--unit", f.unit, "Only this unit's runs");
  sub.add_option("--station", f.station, "Only this station's runs");
  sub.add_option("--mode", f.mode,
                 "Only simulated or hardware runs (simulated runs are kept in a database of "
                 "their own unless --db says otherwise: --mode simulated reads it)")
      ->transform(CLI::Transformer({{"sim", "simulated"}, {"hw", "hardware"}}))
      ->check(CLI::IsMember({"simulated", "hardware"}));
  sub.add_option("--profile", f.profile, "Only runs of this profile (its name)");
  sub.add_option("--since", f.since, "From this UTC date or time (YYYY-MM-DD[THH:MM:SSZ])");
  sub.add_option("--until", f.until, "Up to this UTC date (the whole day) or time");
}

class HistoryCommand final : public RecordsCommand {
 public:
  explicit HistoryCommand(CLI::App& app)
      : RecordsCommand(app, "history", "List recorded runs (one row per unit), newest first",
                       {"table", "csv", "json"}) {
    add_filter_options(sub_, f_);
    sub_.add_option("--outcome", f_.outcome, "Only runs with this outcome (PASS, FAIL, ...)");
    sub_.add_option("--limit", f_.limit, "At most this many rows (0: all)")->default_val(50);
  }
  int run() override {
    records::check_filter(f_);  // a bad date or outcome before any database is opened
    auto store = open(f_.mode == "simulated");
    const auto rows = store->history(f_);
    if (format_ == "json") {
      json a = json::array();
      for (const auto& r : rows)
        a.push_back({{"run_uuid", r.run_uuid},
                     {"id", r.id},
                     {"unit", r.unit},
                     {"station", r.station},
                     {"outcome", r.outcome},
                     {"reason", r.reason},
                     {"started_utc", r.start_utc},
                     {"profile", r.profile},
                     {"measurements", r.measurements},
                     {"failed", r.failed},
                     {"run_dir", r.run_dir}});
      std::printf("%s\n", a.dump(2).c_str());
      return 0;
    }
    if (format_ == "csv") {
      std::printf(
          "run_uuid,id,started_utc,unit,station,profile,outcome,measurements,failed,run_dir,"
          "reason\n");
      for (const auto& r : rows)
        std::printf("%s,%lld,%s,%s,%s,%s,%s,%d,%d,%s,%s\n", r.run_uuid.c_str(),
                    static_cast<long long>(r.id), csv_field(r.start_utc).c_str(),
                    csv_field(r.unit).c_str(), csv_field(r.station).c_str(),
                    csv_field(r.profile).c_str(), r.outcome.c_str(), r.measurements, r.failed,
                    csv_field(r.run_dir).c_str(), csv_field(r.reason).c_str());
      return 0;
    }
    std::printf("database: %s (%s, schema %d)\n", store->connection().where().c_str(),
                store->connection().kind().c_str(), records::kSchemaVersion);
    std::printf("%-5s %-20s %-14s %-12s %-12s %-11s %-7s %s\n", "id", "start_utc", "unit",
                "station", "profile", "outcome", "failed", "run folder / reason");
    for (const auto& r : rows)
      std::printf("%-5lld %-20s %-14s %-12s %-12s %-11s %3d/%-3d %s%s%s\n",
                  static_cast<long long>(r.id), r.start_utc.c_str(), r.unit.c_str(),
                  r.station.c_str(), r.profile.c_str(), r.outcome.c_str(), r.failed, r.measurements,
                  r.run_dir.c_str(), r.reason.empty() ? "" : " - ", r.reason.c_str());
    if (rows.empty()) std::printf("(no runs match)\n");
    return 0;
  }

 private:
  records::Filter f_;
};

class StatsCommand final : public RecordsCommand {
 public:
  explicit StatsCommand(CLI::App& app)
      : RecordsCommand(app, "stats",
                       "Production statistics per measurement: n, yield, first-pass yield, mean, "
                       "sigma, min, max, Cpk; overall and per station",
                       {"table", "csv", "json"}) {
    sub_.add_option("--measurement", measurement_, "Only this measurement (default: every one)");
    add_filter_options(sub_, f_);
    sub_.add_option("--plot", plot_,
                    "With --measurement: a control chart PNG (values in time order, limits, "
                    "mean and ±3 sigma)");
  }
  int run() override {
    if (!plot_.empty() && measurement_.empty()) throw Error("--plot needs --measurement NAME");
    f_.limit = 0;
    records::check_filter(f_);  // a bad date or outcome before any database is opened
    auto store = open(f_.mode == "simulated");
    std::vector<records::Stats> all;
    if (!measurement_.empty()) {
      all.push_back(records::measurement_stats(*store, measurement_, f_, !plot_.empty()));
    } else {
      for (const auto& name : store->measurement_names()) {
        auto st = records::measurement_stats(*store, name, f_);
        if (st.all.n > 0) all.push_back(std::move(st));
      }
    }
    if (!plot_.empty()) {
      // An individuals chart: the values against their start time, the centre line and the
      // control limits at 3 sigma from the moving range (MR-bar / 1.128), every point beyond them
      // named by its unit's serial; the profile's limits where the values share one set.
      const auto& st = all.front();
      bench::ControlChart chart;
      chart.measurement = measurement_;
      chart.title = measurement_ + ", " + std::to_string(st.values.size()) + " runs" +
                    (f_.station.empty() ? "" : " of " + f_.station) +
                    (st.values.empty() ? "" : " from " + st.values.front().start_utc);
      const auto t0 = st.values.empty() ? 0 : utc_seconds(st.values.front().start_utc);
      for (const auto& v : st.values) {
        chart.values.push_back(v.value);
        chart.hours.push_back((utc_seconds(v.start_utc) - t0) / 3600.0);
        chart.units.push_back(v.unit);
      }
      chart.mean = st.all.mean;
      chart.sigma = st.all.sigma_within().value_or(0);
      if (st.all.limit_sets == 1) chart.low = st.all.low, chart.high = st.all.high;
      const auto beyond = bench::draw_control_chart(plot_, chart);
      std::fprintf(stderr, "control chart: %s (%zu values, %zu beyond the control limits%s)\n",
                   plot_.c_str(), chart.values.size(), beyond.size(),
                   beyond.empty() ? "" : (": " + join(beyond)).c_str());
    }
    if (format_ == "json") {
      if (!measurement_.empty()) {
        std::printf("%s\n", records::to_json(all.front()).dump(2).c_str());
      } else {
        json a = json::array();
        for (const auto& st : all) a.push_back(records::to_json(st));
        std::printf("%s\n", a.dump(2).c_str());
      }
      return 0;
    }
    const bool csv = format_ == "csv";
    if (csv)
      std::printf(
          "measurement,station,profile,n,checked,yield,first_pass_yield,mean,sigma,min,max,low,"
          "high,sigma_within,cpk,ppk,capability_note\n");
    else
      std::printf("database: %s\n%-28s %-14s %6s %7s %7s %11s %11s %11s %11s %8s %8s\n",
                  store->connection().where().c_str(), "measurement", "station", "n", "yield",
                  "fpy", "mean", "sigma", "min", "max", "cpk", "ppk");
    std::vector<std::string> notes;
    auto line = [&](const std::string& m, const std::string& station, const records::Summary& s,
                    const std::string& profile = "") {
      const auto mean = s.n ? std::optional<double>(s.mean) : std::nullopt;
      const auto mn = s.n ? std::optional<double>(s.min) : std::nullopt;
      const auto mx = s.n ? std::optional<double>(s.max) : std::nullopt;
      if (csv) {
        std::printf("%s,%s,%s,%lld,%lld,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s\n",
                    csv_field(m).c_str(), csv_field(station).c_str(), csv_field(profile).c_str(),
                    static_cast<long long>(s.n), static_cast<long long>(s.checked),
                    num(s.yield(), "%.17g").c_str(), num(s.first_pass_yield(), "%.17g").c_str(),
                    num(mean, "%.17g").c_str(), num(s.sigma(), "%.17g").c_str(),
                    num(mn, "%.17g").c_str(), num(mx, "%.17g").c_str(), num(s.low, "%.17g").c_str(),
                    num(s.high, "%.17g").c_str(), num(s.sigma_within(), "%.17g").c_str(),
                    num(s.cpk(), "%.17g").c_str(), num(s.ppk(), "%.17g").c_str(),
                    csv_field(s.capability_note()).c_str());
      } else {
        std::printf("%-28s %-14s %6lld %7s %7s %11s %11s %11s %11s %8s %8s\n", m.c_str(),
                    station.c_str(), static_cast<long long>(s.n), num(s.yield(), "%.4f").c_str(),
                    num(s.first_pass_yield(), "%.4f").c_str(), num(mean).c_str(),
                    num(s.sigma()).c_str(), num(mn).c_str(), num(mx).c_str(),
                    num(s.cpk(), "%.3f").c_str(), num(s.ppk(), "%.3f").c_str());
        if (!s.capability_note().empty() && s.capability_note() != "no limit")
          notes.push_back(m + (m.empty() ? "" : " ") + station +
                          ": no Cpk/Ppk: " + s.capability_note());
      }
    };
    for (const auto& st : all) {
      line(st.measurement, csv ? "" : "(all)", st.all);
      for (const auto& [id, s] : st.stations) line(csv ? st.measurement : "", id, s);
      if (st.groups.size() > 1)
        for (const auto& g : st.groups)
          line(csv ? st.measurement : "", csv ? "" : "profile " + g.profile, g.summary, g.profile);
    }
    for (const auto& n : notes) std::printf("  %s\n", n.c_str());
    if (all.empty() && !csv) std::printf("(no measurement values match)\n");
    return 0;
  }

 private:
  records::Filter f_;
  std::string measurement_, plot_;
};

class SyncCommand final : public Command {
 public:
  explicit SyncCommand(CLI::App& app)
      : Command(app, "sync",
                "Send the records waiting in the outbox (runs whose database could not be "
                "reached) to the results database") {
    db_ = add_db_option(sub_, db_path_, false);
    sub_.add_flag("--any-target", any_,
                  "Send every waiting record to this database, also those meant for another");
    sub_.add_option("--outbox", outbox_,
                    "The outbox folder (default " + records::outbox_dir() + ")");
    add_station_option(sub_, station_file_);
    sub_.add_option("--run", runs_,
                    "Also send these run folders' records, read from their files (a run recorded "
                    "nowhere, or into another database); one already there is skipped, one whose "
                    "files no longer match the SHA-256 its run wrote is refused (exit 1)")
        ->check(CLI::ExistingDirectory);
  }
  int run() override {
    const std::string db = resolve_db(db_, db_path_, station_file_);
    int refused = 0;
    if (!runs_.empty()) {
      records::Store store(db);
      for (const auto& dir : runs_) {
        records::RunRecord rec;
        try {
          rec = bench::run_record_of_folder(dir);
        } catch (const std::exception& e) {  // the others still go; the exit code says so
          std::fprintf(stderr, "hilbench: refused: %s\n", e.what());
          ++refused;
          continue;
        }
        const auto ids = store.put({rec}).front();
        if (ids.empty())
          std::printf("%s: already in %s\n", dir.c_str(), store.connection().where().c_str());
        else
          std::printf("%s: stored as run %lld in %s\n", dir.c_str(),
                      static_cast<long long>(ids.front()), store.connection().where().c_str());
      }
    }
    const std::string outbox = outbox_.empty() ? records::outbox_dir() : outbox_;
    const auto rep = records::sync(outbox, db, any_);
    std::printf("outbox %s -> %s: %d stored, %d already there, %d waiting\n", outbox.c_str(),
                records::target_name(db).c_str(), rep.stored, rep.already, rep.waiting);
    for (const auto& u : rep.unreadable)
      std::fprintf(stderr, "hilbench: not a record (left in place): %s\n", u.c_str());
    if (!rep.error.empty()) {
      std::fprintf(stderr, "hilbench: not sent: %s\n", rep.error.c_str());
      return 2;
    }
    return rep.unreadable.empty() && refused == 0 ? 0 : 1;
  }

 private:
  std::string db_path_, outbox_, station_file_;
  std::vector<std::string> runs_;
  bool any_ = false;
  CLI::Option* db_ = nullptr;
};

class CalibrationCommand final : public RecordsCommand {
 public:
  explicit CalibrationCommand(CLI::App& app)
      : RecordsCommand(app, "calibration",
                       "Print a unit's latest accepted calibration (every quality gate passed), "
                       "to program or audit it: calibrated = matrix * (raw - offset), gauss. "
                       "json: offset, matrix, field, fit quality, gates, scale factors, "
                       "non-orthogonality and 1 sigma; c-header: static C arrays for firmware "
                       "(--c-type, --c-unit), the run and fit quality in a comment; csv: one row",
                       {"json", "c-header", "csv"}) {
    sub_.add_option("--unit", unit_, "The unit's serial number")->required();
    c_type_opt_ =
        sub_.add_option("--c-type", c_type_, "With --format c-header: the numbers' C type")
            ->check(CLI::IsMember({"double", "float"}))
            ->default_val("double");
    c_unit_opt_ =
        sub_.add_option("--c-unit", c_unit_,
                        "With --format c-header: the offset (and the calibrated output) in gauss "
                        "or in the HMR2300R's counts (15,000 counts = 1 gauss, as it sends them)")
            ->check(CLI::IsMember({"gauss", "counts"}))
            ->default_val("gauss");
  }
  int run() override {
    if (format_ != "c-header" && (c_type_opt_->count() || c_unit_opt_->count()))
      throw Error("--c-type and --c-unit apply to --format c-header only");
    auto store = open();
    const auto c = store->latest_calibration(unit_);
    if (!c)
      throw Error("no accepted calibration of unit '" + unit_ + "' in " +
                  store->connection().where());
    const auto& k = c->calibration;
    if (format_ == "json") {
      json m = json::array();
      for (int r = 0; r < 3; ++r)
        m.push_back({k.matrix[3 * r], k.matrix[3 * r + 1], k.matrix[3 * r + 2]});
      json j = {
          {"unit", c->unit},
          {"run_uuid", c->run_uuid},
          {"run_dir", c->run_dir},
          {"station", c->station},
          {"started_utc", c->start_utc},
          {"method", k.method},
          {"offset_gauss", k.offset},
          {"matrix", m},
          {"field_gauss", k.field_gauss ? json(*k.field_gauss) : json(nullptr)},
          {"residual_rms_pct", k.residual_rms_pct ? json(*k.residual_rms_pct) : json(nullptr)},
          {"sphere_coverage", k.sphere_coverage ? json(*k.sphere_coverage) : json(nullptr)},
          {"condition", k.condition ? json(*k.condition) : json(nullptr)},
          {"quality", k.document.value("quality", json::object())}};
      for (const char* key :
           {"scale_factors", "non_orthogonality_deg", "offset_sigma", "scale_factors_sigma",
            "non_orthogonality_sigma_deg", "misalignment_deg"})
        if (k.document.contains(key)) j[key] = k.document[key];
      std::printf("%s\n", j.dump(2).c_str());
    } else if (format_ == "csv") {
      std::printf(
          "unit,run_uuid,started_utc,method,offset_x,offset_y,offset_z,m11,m12,m13,m21,"
          "m22,m23,m31,m32,m33\n%s,%s,%s,%s",
          csv_field(c->unit).c_str(), c->run_uuid.c_str(), c->start_utc.c_str(), k.method.c_str());
      for (double v : k.offset) std::printf(",%.17g", v);
      for (double v : k.matrix) std::printf(",%.17g", v);
      std::printf("\n");
    } else {
      std::fputs(c_header(*c, c_type_ == "float", c_unit_ == "counts").c_str(), stdout);
    }
    return 0;
  }

 private:
  // A C literal of v for the type: 17 digits for double, 9 for float (each round-trips), with a
  // point so that float's suffix makes a float literal.
  static std::string c_literal(double v, bool as_float) {
    char buf[40];
    std::snprintf(buf, sizeof buf, as_float ? "%.9g" : "%.17g", v);
    std::string out(buf);
    if (out.find_first_of(".en") == std::string::npos) out += ".0";
    return as_float ? out + "f" : out;
  }
  static std::string c_header(const records::StoredCalibration& c, bool as_float, bool counts) {
    const auto& k = c.calibration;
    std::string id;
    for (char ch : c.unit) id += std::isalnum(static_cast<unsigned char>(ch)) ? ch : '_';
    const double scale = counts ? sensors::hmr2300r::kCountsPerGauss : 1.0;
    const std::string type = as_float ? "float" : "double", unit = counts ? "COUNTS" : "GAUSS";
    auto opt = [](const std::optional<double>& v, const char* fmt) {
      if (!v) return std::string("unknown");
      char buf[40];
      std::snprintf(buf, sizeof buf, fmt, *v);
      return std::string(buf);
    };
    std::string sigma = "not computed";
    if (k.document.contains("offset_sigma")) {
      sigma.clear();
      for (const auto& v : k.document["offset_sigma"])
        sigma += (sigma.empty() ? "" : ", ") + opt(v.get<double>() * scale, "%.3g");
    }
    // The comment holds what the run record names: a header found in firmware years later says
    // where it came from and how good the fit was.
    std::string h = "/* hilbench calibration of unit " + c.unit + "\n   run " + c.run_uuid +
                    ", started " + c.start_utc + ", station " + c.station + ", method " + k.method +
                    "\n   fit: residual " + opt(k.residual_rms_pct, "%.3g") +
                    " % of |B| RMS, sphere coverage " + opt(k.sphere_coverage, "%.3g") +
                    ", condition " + opt(k.condition, "%.3g") + ", field " +
                    opt(k.field_gauss, "%.5g") + " gauss\n   offset 1 sigma (x, y, z): " + sigma +
                    (counts ? " counts" : " gauss") +
                    "\n   calibrated = HB_CAL_MATRIX * (raw - HB_CAL_OFFSET_" + unit + "), in " +
                    (counts ? "HMR2300R counts (15,000 counts = 1 gauss)" : "gauss") + "; " + type +
                    ". */\n#ifndef HB_CAL_" + id + "_H\n#define HB_CAL_" + id + "_H\n";
    if (counts) h += "#define HB_CAL_COUNTS_PER_GAUSS " + c_literal(scale, as_float) + "\n";
    h += "static const " + type + " HB_CAL_OFFSET_" + unit + "[3] = {";
    for (int i = 0; i < 3; ++i) h += (i ? ", " : "") + c_literal(k.offset[i] * scale, as_float);
    h += "};\nstatic const " + type + " HB_CAL_MATRIX[3][3] = {\n";
    for (int r = 0; r < 3; ++r) {
      h += "    {";
      for (int col = 0; col < 3; ++col)
        h += (col ? ", " : "") + c_literal(k.matrix[3 * r + col], as_float);
      h += r < 2 ? "},\n" : "}\n";
    }
    return h + "};\n#endif\n";
  }

  std::string unit_, c_type_, c_unit_;
  CLI::Option *c_type_opt_ = nullptr, *c_unit_opt_ = nullptr;
};

}  // namespace

std::unique_ptr<Command> add_history(CLI::App& app) {
  return std::make_unique<HistoryCommand>(app);
}
std::unique_ptr<Command> add_stats(CLI::App& app) {
  return std::make_unique<StatsCommand>(app);
}
std::unique_ptr<Command> add_sync(CLI::App& app) {
  return std::make_unique<SyncCommand>(app);
}
std::unique_ptr<Command> add_calibration(CLI::App& app) {
  return std::make_unique<CalibrationCommand>(app);
}

}  // namespace hilbench::cli
