#include "hilbench/bench/runfiles.hpp"

#include "hilbench/analysis/calibration.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "hilbench/analysis/metrics.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/layout.hpp"
#include "hilbench/bench/names.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/sensors/capture.hpp"
#include "hilbench/version.hpp"

namespace hilbench::bench {

void write_json(const std::filesystem::path& p, const nlohmann::json& j) {
  core::write_file(p.string(), j.dump(2) + "\n");
}

namespace fs = std::filesystem;

TableTruth::TableTruth(const app::Table& table)
    : v_(table.rows.values().data()),
      w_(table.rows.width()),
      n_(table.rows.size()),
      t_(table.column("t_s")) {
  const char* axes[3] = {"roll", "pitch", "yaw"};
  for (int a = 0; a < 3; ++a) {
    ang_[a] = table.column(std::string(axes[a]) + "_deg");
    rate_[a] = table.column(std::string(axes[a]) + "_rate_dps");
  }
  for (size_t j = 0; j < n_; ++j) {
    if (j && !(at(j, t_) > at(j - 1, t_)))
      throw Error("table.csv:" + std::to_string(table.line_of(j)) +
                  ": t_s is not after the previous poll's");
    for (int a = 0; a < 3; ++a)
      if (!std::isfinite(at(j, ang_[a])))
        throw Error("table.csv:" + std::to_string(table.line_of(j)) + ": " +
                    table.columns[ang_[a]] + " is not a number: the truth would have a hole");
  }
}

bool TableTruth::angles_at(double t_s, std::array<double, 3>& deg, size_t* hint,
                           bool* at_rest) const {
  // The interval j with t_j < t_s <= t_{j+1} (j = 0 at the first poll), as the linear walk of
  // interpolate_hermite finds it.
  size_t j;
  if (hint && *hint + 1 < n_ && at(*hint, t_) < t_s) {
    j = *hint;
    while (j + 1 < n_ && at(j + 1, t_) < t_s) ++j;
  } else {
    size_t lo = 0, hi = n_;  // first row with t >= t_s
    while (lo < hi) {
      const size_t mid = (lo + hi) / 2;
      if (at(mid, t_) < t_s)
        lo = mid + 1;
      else
        hi = mid;
    }
    j = lo ? lo - 1 : 0;
  }
  if (hint) *hint = j;
  if (!(j + 1 < n_ && at(j, t_) <= t_s)) return false;
  for (int a = 0; a < 3; ++a)
    deg[a] = analysis::hermite_between(t_s, at(j, t_), at(j + 1, t_), at(j, ang_[a]),
                                       at(j + 1, ang_[a]), at(j, rate_[a]), at(j + 1, rate_[a]));
  if (at_rest) {
    *at_rest = true;
    for (int a = 0; a < 3; ++a)
      if (!(std::abs(at(j, rate_[a])) <= kRestRateDps &&
            std::abs(at(j + 1, rate_[a])) <= kRestRateDps))
        *at_rest = false;
  }
  return true;
}

double model_field_gauss(const nlohmann::json& cj, const analysis::Calibration& cal) {
  if (!cj.contains("reference_field_gauss")) return cal.field_magnitude;
  const auto& h = cj["reference_field_gauss"];
  return Eigen::Vector3d(h[0].get<double>(), h[1].get<double>(), h[2].get<double>()).norm();
}

std::string derived_csv(const std::string& dir, const std::string& name, bool gzip) {
  return (fs::path(dir) / name).string() + (gzip ? ".gz" : "");
}

bool compressed_csv(const nlohmann::json& manifest) {
  return manifest.value("csv_compression", "none") == "gzip";
}

size_t write_mag_files(const std::string& dir, const std::vector<sensors::MagSample>& samples,
                       double rate_hz, const app::Table& table, bool gzip) {
  const auto t_mag = analysis::grid_sample_times(
      samples.size(), [&](size_t k) { return samples[k].t_rx_s; }, rate_hz);
  {
    app::CsvWriter mag(
        derived_csv(dir, "mag.csv", gzip), {"t_s", "x_gauss", "y_gauss", "z_gauss", "t_rx_s"},
        {kTimeDecimals, kGaussDecimals, kGaussDecimals, kGaussDecimals, kTimeDecimals});
    for (size_t i = 0; i < samples.size(); ++i) {
      const auto& g = samples[i].field_gauss;
      mag.row({t_mag[i], g[0], g[1], g[2], samples[i].t_rx_s});
    }
    mag.close();
  }
  const TableTruth truth(table);
  app::CsvWriter out(derived_csv(dir, "truth.csv", gzip),
                     {"t_s", "roll_deg", "pitch_deg", "yaw_deg"},
                     {kTimeDecimals, kDegDecimals, kDegDecimals, kDegDecimals});
  // Only samples the table's polls span have a truth: the others get no row (join on t_s).
  std::array<double, 3> deg{};
  size_t hint = 0;
  for (const double t : t_mag)
    if (truth.angles_at(t, deg, &hint)) out.row({t, deg[0], deg[1], deg[2]});
  out.close();
  return samples.size();
}

void write_steps(const std::string& path, const std::vector<StepStart>& steps) {
  errno = 0;
  std::ofstream o(path);
  o << "step,line,what,t_start_s,kind\n" << std::setprecision(10);
  for (const auto& s : steps)
    o << s.step << ',' << s.line << ",\"" << s.what << "\"," << s.t_s << ',' << s.kind << '\n';
  o.close();
  if (!o) throw core::io_error(path, "write failed");
}

std::vector<StepStart> read_steps(const std::string& path) {
  std::vector<StepStart> rows;
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line)) return rows;
  while (std::getline(in, line)) {
    // `what` is quoted and holds no quote (a step's kind or its generated label).
    const auto c1 = line.find(','), q1 = line.find('"'), q2 = line.rfind('"');
    if (c1 == std::string::npos || q1 == std::string::npos || q2 <= q1 || q1 < c1 + 2) continue;
    const auto c_kind = line.find(',', q2 + 2);
    rows.push_back({std::strtoul(line.c_str(), nullptr, 10), std::atoi(line.c_str() + c1 + 1),
                    line.substr(q1 + 1, q2 - q1 - 1), std::atof(line.c_str() + q2 + 2),
                    c_kind == std::string::npos ? "" : line.substr(c_kind + 1)});
  }
  return rows;
}

void write_gnss_file(const std::string& dir, const std::vector<sensors::GnssFix>& fixes) {
  std::ofstream g(fs::path(dir) / "gnss.csv");
  g << "t_s,time_utc,lat_deg,lon_deg,alt_msl_m,alt_hae_m,speed_mps,course_deg,fix,num_sats,hdop,"
       "vn_mps,ve_mps,vd_mps\n";
  g << std::setprecision(10);
  auto cell = [&](double v, bool last = false) {
    if (std::isfinite(v)) g << v;
    g << (last ? '\n' : ',');
  };
  for (const auto& f : fixes) {
    g << f.t_s << ',' << f.time_utc << ',';
    cell(f.lat_deg), cell(f.lon_deg), cell(f.alt_msl_m), cell(f.alt_hae_m()), cell(f.speed_mps),
        cell(f.course_deg);
    g << f.fix_quality << ',' << f.num_sats << ',';
    cell(f.hdop), cell(f.vn_mps), cell(f.ve_mps), cell(f.vd_mps, true);
  }
  g.close();
  if (!g) throw core::io_error((fs::path(dir) / "gnss.csv").string(), "write failed");
}

namespace {
// table.csv's columns: the time on the host's base, then as a poll has them.
std::vector<std::string> table_columns() {
  return {"t_s",
          "roll_deg",
          "pitch_deg",
          "yaw_deg",
          "roll_rate_dps",
          "pitch_rate_dps",
          "yaw_rate_dps",
          "roll_target_deg",
          "pitch_target_deg",
          "yaw_target_deg",
          "t_rx_s"};
}
}  // namespace

app::Table table_of_polls(const std::vector<TablePoll>& polls) {
  double ctrl_offset = 0;
  if (!polls.empty()) {
    ctrl_offset = 1e300;
    for (const auto& s : polls) ctrl_offset = std::min(ctrl_offset, s.t_rx_s - s.t_ctrl_s);
  }
  app::Table tab{table_columns(), {}};
  for (const auto& s : polls) {
    const double t = s.t_ctrl_s + ctrl_offset;
    if (!tab.rows.empty() && !(t > tab.rows.back()[0])) continue;
    tab.rows.push_back({t, s.pos_deg[0], s.pos_deg[1], s.pos_deg[2], s.rate_dps[0], s.rate_dps[1],
                        s.rate_dps[2], s.target_deg[0], s.target_deg[1], s.target_deg[2],
                        s.t_rx_s});
  }
  return tab;
}

namespace {
const char* const kPollColumns =
    "t_rx_s,t_ctrl_s,roll_deg,pitch_deg,yaw_deg,roll_rate_dps,pitch_rate_dps,yaw_rate_dps,"
    "roll_target_deg,pitch_target_deg,yaw_target_deg";
}  // namespace

TablePollLog::TablePollLog(const std::string& path) : path_(path) {
  errno = 0;
  out_.open(path);
  out_ << kPollColumns << '\n';
  out_.flush();
  if (!out_) throw core::io_error(path, "cannot write");
  out_ << std::setprecision(17);
}

void TablePollLog::write(const TablePoll& p) {
  out_ << p.t_rx_s << ',' << p.t_ctrl_s;
  for (const auto* v : {&p.pos_deg, &p.rate_dps, &p.target_deg})
    for (double x : *v) out_ << ',' << x;
  out_ << '\n';
  out_.flush();
  if (!out_) throw core::io_error(path_, "write failed");
}

app::Table table_of_poll_log(const std::string& path) {
  // The columns by name (the log's own header), the numbers as read_table_polls parses them.
  std::array<size_t, 11> col{};
  auto header = [&](const std::vector<std::string>& columns) {
    const app::Table head{columns, {}};
    const auto names = app::split_cells(kPollColumns);
    for (size_t k = 0; k < col.size(); ++k) col[k] = head.column(names.at(k));
  };
  // As table_of_polls: the controller's time on the host's base by the least link delay seen.
  size_t n = 0;
  double ctrl_offset = 1e300;
  app::for_each_row(path, header, [&](std::span<const double> r, int) {
    ctrl_offset = std::min(ctrl_offset, r[col[0]] - r[col[1]]), ++n;
  });
  if (!n) ctrl_offset = 0;
  app::Table tab{table_columns(), {}};
  tab.rows.reserve(n, tab.columns.size());
  app::for_each_row(path, header, [&](std::span<const double> r, int) {
    const double t = r[col[1]] + ctrl_offset;
    if (!tab.rows.empty() && !(t > tab.rows.back()[0])) return;
    tab.rows.push_back({t, r[col[2]], r[col[3]], r[col[4]], r[col[5]], r[col[6]], r[col[7]],
                        r[col[8]], r[col[9]], r[col[10]], r[col[0]]});
  });
  return tab;
}

std::vector<TablePoll> read_table_polls(const std::string& path) {
  const std::string text = core::read_file(path);
  std::vector<TablePoll> polls;
  size_t at = text.find('\n');
  int line = 1;
  while (at != std::string::npos && at + 1 < text.size()) {
    const size_t begin = at + 1, end = text.find('\n', begin);
    ++line;
    if (end == std::string::npos) break;  // the last row, cut short by a crash: not a poll
    double v[11];
    const char* p = text.data() + begin;
    const char* const stop = text.data() + end;
    int n = 0;
    for (; n < 11 && p < stop; ++n) {
      const auto r = std::from_chars(p, stop, v[n]);
      if (r.ec != std::errc()) break;
      p = r.ptr < stop && *r.ptr == ',' ? r.ptr + 1 : r.ptr;
    }
    if (n != 11 || p != stop)
      throw Error(path + ":" + std::to_string(line) + ": expected " + kPollColumns);
    TablePoll t;
    t.t_rx_s = v[0], t.t_ctrl_s = v[1];
    for (int a = 0; a < 3; ++a)
      t.pos_deg[a] = v[2 + a], t.rate_dps[a] = v[5 + a], t.target_deg[a] = v[8 + a];
    polls.push_back(t);
    at = end;
  }
  return polls;
}

namespace {
// A fix's velocity: the receiver's NED velocity where it gives one (UBX), else north and east from
// speed and course (NMEA RMC/VTG; vd unknown).
GnssTrackPoint track_point(double t_s, double alt_hae_m, double speed_mps, double course_deg,
                           double vn_mps, double ve_mps, double vd_mps) {
  GnssTrackPoint p{t_s, alt_hae_m, vn_mps, ve_mps, vd_mps};
  if (!std::isfinite(vn_mps) || !std::isfinite(ve_mps)) {
    const bool moving = std::isfinite(speed_mps) && std::isfinite(course_deg);
    p.vn_mps = moving ? speed_mps * std::cos(course_deg * M_PI / 180) : 0;
    p.ve_mps = moving ? speed_mps * std::sin(course_deg * M_PI / 180) : 0;
  }
  return p;
}
}  // namespace

GnssSite read_gnss_site(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot open");
  std::string line;
  std::getline(in, line);
  GnssSite s;
  while (std::getline(in, line)) {
    // Every field, empty ones too (the velocity of an NMEA fix).
    const std::vector<std::string> f = app::split_cells(line);
    if (f.size() < 11 || f[8].empty() || std::stoi(f[8]) <= 0 || f[2].empty() || f[5].empty())
      continue;
    auto num = [&](size_t i) { return i < f.size() && !f[i].empty() ? std::stod(f[i]) : NAN; };
    s.track.push_back(track_point(num(0), num(5), num(6), num(7), num(11), num(12), num(13)));
    if (s.fixes++ == 0) {
      s.lat = std::stod(f[2]);
      s.lon = std::stod(f[3]);
      s.alt_hae = std::stod(f[5]);
    }
    // The date from the first fix that says it (an epoch a capture starts in the middle of, or
    // one before the first RMC, has only a time).
    if (s.date.empty() && f[1].size() >= 10 && f[1][4] == '-') s.date = f[1].substr(0, 10);
  }
  if (s.fixes && (s.date.size() != 10 || s.date[4] != '-'))
    throw Error(path + ": the fixes carry no date (no RMC)");
  return s;
}

GnssSite site_of_fixes(const std::vector<sensors::GnssFix>& fixes) {
  // As gnss.csv writes them (10 significant digits), so a re-analysis sees the same site.
  auto written = [](double v) {
    std::ostringstream o;
    o << std::setprecision(10) << v;
    return std::stod(o.str());
  };
  GnssSite s;
  for (const auto& f : fixes) {
    if (!(f.fix_quality > 0) || !std::isfinite(f.lat_deg) || !std::isfinite(f.alt_hae_m()))
      continue;
    auto w = [&](double v) { return std::isfinite(v) ? written(v) : v; };
    s.track.push_back(track_point(w(f.t_s), w(f.alt_hae_m()), w(f.speed_mps), w(f.course_deg),
                                  w(f.vn_mps), w(f.ve_mps), w(f.vd_mps)));
    if (s.fixes++ == 0) {
      s.lat = written(f.lat_deg);
      s.lon = written(f.lon_deg);
      s.alt_hae = written(f.alt_hae_m());
    }
    if (s.date.empty() && f.time_utc.size() >= 10 && f.time_utc[4] == '-')
      s.date = f.time_utc.substr(0, 10);
  }
  if (s.fixes && (s.date.size() != 10 || s.date[4] != '-'))
    throw Error("gnss: the fixes carry no date (no RMC)");
  return s;
}

std::string gnss_capture_file(const Profile& profile) {
  return "raw/" + profile.gnss.model + ".bin";
}

namespace {

// The receiver's fixes again from the run's capture.
std::vector<sensors::GnssFix> replay_gnss(const fs::path& run_dir, const Profile& profile) {
  const auto c = sensors::read_run_capture((run_dir / gnss_capture_file(profile)).string());
  sensors::StreamStats stats;
  return sensors::gnss_model(profile.gnss.model).replay(c.bytes, c.chunks, &stats);
}

// One unit's samples again from its raw capture, into out (mag.csv, truth.csv); their count.
size_t replay_unit(const fs::path& unit_dir, const nlohmann::json& unit, const Profile& profile,
                   const app::Table& table, const fs::path& out, bool gzip,
                   sensors::StreamStats& stats) {
  const auto& model = sensors::magnetometer_model(unit.value("model", profile.mag.model));
  const fs::path raw = unit_dir / unit.at("raw").at("file").get<std::string>();
  // A polled unit's rate is its poll's, not the profile's (the manifest says which).
  const double rate_hz = unit.value("rate_hz", double(profile.mag.rate_hz));
  sensors::MagSettings settings = profile.mag;
  settings.rate_hz = static_cast<int>(std::lround(rate_hz));
  const auto capture = sensors::read_run_capture(raw.string());
  const auto samples =
      model.replay(capture.bytes, capture.chunks,
                   unit.at("raw").value("stream_start_offset", uint64_t{0}), settings, &stats);
  fs::create_directories(out);
  return write_mag_files(out.string(), samples, rate_hz, table, gzip);
}

}  // namespace

nlohmann::json load_json_file(const std::string& path) {
  const std::string text = core::read_file(path);
  if (text.find_first_not_of(" \t\r\n") == std::string::npos)
    throw Error(path + ": empty (not written, or cut short)");
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw Error(path + ": not valid JSON at byte " + std::to_string(e.byte) +
                " (a file cut short, or not one of hilbench's)");
  }
}

namespace {
nlohmann::json reanalyze_into(const fs::path& run_dir, const fs::path& out, nlohmann::json man,
                              const Profile& profile);
}  // namespace

namespace {
// A manifest's wrong type or missing field, named with its file (nlohmann's message names the
// type; JSON_DIAGNOSTICS would add the field's path, but GCC 12 warns through it in every file).
template <typename F>
auto naming_manifest(const std::string& run_dir, F&& f) {
  try {
    return f();
  } catch (const nlohmann::json::exception& e) {
    throw Error((fs::path(run_dir) / "manifest.json").string() + ": " + e.what());
  }
}
nlohmann::json reanalyze_folder(const std::string& run_dir_s, const std::string& out_dir_s);
nlohmann::json recover_folder(const std::string& run_dir_s, const std::string& db_path);
}  // namespace

nlohmann::json reanalyze(const std::string& run_dir_s, const std::string& out_dir_s) {
  return naming_manifest(run_dir_s, [&] { return reanalyze_folder(run_dir_s, out_dir_s); });
}

nlohmann::json recover_interrupted(const std::string& run_dir_s, const std::string& db_path) {
  return naming_manifest(run_dir_s, [&] { return recover_folder(run_dir_s, db_path); });
}

namespace {
nlohmann::json reanalyze_folder(const std::string& run_dir_s, const std::string& out_dir_s) {
  const fs::path run_dir(run_dir_s), out(out_dir_s);
  const fs::path man_path = run_dir / "manifest.json";
  if (!fs::exists(man_path)) throw Error(run_dir_s + ": not a run folder (no manifest.json)");
  nlohmann::json man = load_json_file(man_path.string());
  const std::string profile_file = man.at("profile").at("file").get<std::string>();
  const Profile profile = load_profile(profile_file);
  if (profile.sha256 != man["profile"]["sha256"].get<std::string>())
    throw Error(profile_file +
                ": the profile changed since the run (SHA-256 differs); its limits "
                "would not be the run's");
  // A run refused before it logged (a unit that did not answer, a limit) captured nothing: say
  // that, not which capture file is missing.
  if (!fs::exists(run_dir / gnss_capture_file(profile)) && man.value("outcome", "") != "RUNNING")
    throw Error(run_dir_s + ": the run ended " + man.value("outcome", "?") +
                " before it logged anything (" + man.value("reason", "no reason recorded") +
                "): there is nothing to analyse");
  if (fs::exists(out)) throw Error(out_dir_s + ": already exists (never overwritten)");
  fs::create_directories(out);
  try {
    return reanalyze_into(run_dir, out, man, profile);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(out, ec);  // a failed try leaves nothing that would block the next one
    throw;
  }
}

}  // namespace

namespace {

nlohmann::json reanalyze_into(const fs::path& run_dir, const fs::path& out, nlohmann::json man,
                              const Profile& profile) {
  const auto fixes = replay_gnss(run_dir, profile);
  const bool gzip = compressed_csv(man);
  const std::string table_csv = app::resolve_csv((run_dir / "table.csv").string());
  fs::copy_file(table_csv, out / fs::path(table_csv).filename());
  const app::Table table = app::read_csv((out / "table.csv").string());
  write_gnss_file(out.string(), fixes);
  const GnssSite site = site_of_fixes(fixes);
  man["reanalysis_of"] = fs::absolute(run_dir).string();
  man["counts"]["gnss_fixes"] = fixes.size();
  // A manifest from before several units has no units list: its one capture is named at the top.
  nlohmann::json units = man.value("units", nlohmann::json::array());
  if (units.empty()) units.push_back({{"dir", "."}});
  const RunLayout layout(out, units.size());
  const analysis::ReferenceField wmm(app::magnetic_dir());
  std::vector<UnitResult> results;
  for (auto& unit : units) {
    if (layout.one_unit() && !unit.contains("raw"))
      unit["raw"] = man.at("raw").at(profile.mag.model);
    const std::string serial = unit.value("serial", man.value("unit", "unknown"));
    const fs::path to = RunLayout::folder_of(out, unit);
    sensors::StreamStats hs;
    const size_t n_samples =
        replay_unit(RunLayout::folder_of(run_dir, unit), unit, profile, table, to, gzip, hs);
    // The one unit's counts are the run's (manifest.json has them at the top).
    nlohmann::json counts =
        layout.one_unit() ? man["counts"] : unit.value("counts", nlohmann::json::object());
    counts["mag_samples"] = n_samples;
    counts["mag_dropped_bytes"] = hs.dropped_bytes;
    if (layout.one_unit()) man["counts"] = counts;
    const auto r = analyze_unit(UnitInput{(to / "mag.csv").string(), table, site, wmm, counts,
                                          unit.value("rate_hz", double(profile.mag.rate_hz))},
                                profile, layout.unit_context(man, serial), to.string());
    results.push_back({serial, core::outcome_or_error(r.at("verdict").get<std::string>()),
                       r.value("reason", ""), to.string(), r});
  }
  const auto [verdict, reason] = layout.judge(results, man);
  const nlohmann::json res = layout.run_results_file(results, man, verdict, reason);
  write_json(out / "results.json", res);
  seal_manifest(out.string(), man);
  write_json(out / "manifest.json", man);
  return res;
}

}  // namespace

bool run_was_interrupted(const std::string& run_dir) {
  const nlohmann::json man = load_json_file((fs::path(run_dir) / "manifest.json").string());
  if (man.value("outcome", "") != "RUNNING") return false;
  const int fd = ::open((fs::path(run_dir) / kRunningLockFile).c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0) return true;  // RUNNING without its lock file: its process is gone
  const bool free = ::flock(fd, LOCK_EX | LOCK_NB) == 0;
  ::close(fd);
  return free;
}

namespace {
nlohmann::json recover_folder(const std::string& run_dir_s, const std::string& db_path) {
  const fs::path run_dir(run_dir_s);
  if (!run_was_interrupted(run_dir_s))
    throw Error(run_dir_s + ": not an interrupted run (finished, or still running)");
  nlohmann::json man = load_json_file((run_dir / "manifest.json").string());
  const Profile profile = load_profile(man.at("profile").at("file").get<std::string>());
  // The truth as far as the table was polled, then each capture as far as it was written.
  std::vector<TablePoll> polls;
  if (fs::exists(run_dir / "raw/table_polls.csv"))
    polls = read_table_polls((run_dir / "raw/table_polls.csv").string());
  app::Table table = table_of_polls(polls);
  app::write_csv(derived_csv(run_dir.string(), "table.csv", compressed_csv(man)), table);
  table = app::as_written(std::move(table));
  std::vector<sensors::GnssFix> fixes;
  if (fs::exists(run_dir / gnss_capture_file(profile))) fixes = replay_gnss(run_dir, profile);
  write_gnss_file(run_dir.string(), fixes);
  const double reached_s = table.rows.empty() ? 0.0 : table.rows.back()[0];
  char when[96];
  std::snprintf(when, sizeof when, "%.1f s into the run", reached_s);
  const std::string reason =
      std::string("interrupted: the run's process ended before the run did (killed or crashed) ") +
      (polls.empty() ? "before the table was first polled" : when) +
      "; recovered from the raw captures, no verdict";
  std::vector<UnitResult> units;
  size_t samples = 0;
  const RunLayout layout(run_dir, man["units"].size());
  for (auto& unit : man["units"]) {
    if (!unit.contains("raw")) continue;  // died before its stream started: nothing logged
    const std::string serial = unit.value("serial", man.value("unit", "unknown"));
    const fs::path dir = RunLayout::folder_of(run_dir, unit);
    sensors::StreamStats hs;
    const size_t n_samples = replay_unit(dir, unit, profile, table, dir, compressed_csv(man), hs);
    samples += n_samples;
    unit["counts"] = {{"mag_samples", n_samples}, {"mag_dropped_bytes", hs.dropped_bytes}};
    UnitResult u{serial,
                 core::Outcome::kInterrupted,
                 reason,
                 fs::absolute(dir).string(),
                 {{"verdict", core::name(core::Outcome::kInterrupted)},
                  {"reason", reason},
                  {"measurements", nlohmann::json::array()}}};
    if (layout.unit_results_apart()) write_json(dir / "results.json", u.results);
    units.push_back(u);
  }
  man["outcome"] = core::name(core::Outcome::kInterrupted);
  man["reason"] = reason;
  man["counts"] = {
      {"mag_samples", samples}, {"gnss_fixes", fixes.size()}, {"table_polls", polls.size()}};
  man["recovered"] = {{"code_version", kCodeVersion}};
  const nlohmann::json res =
      layout.run_results_file(units, man, core::Outcome::kInterrupted, reason);
  write_json(run_dir / "results.json", res);
  seal_manifest(run_dir.string(), man);
  write_json(run_dir / "manifest.json", man);
  std::error_code ec;
  fs::remove(run_dir / kRunningLockFile, ec);
  // The record the run never made, in the database the run was given (or the one asked for).
  const std::string db =
      !db_path.empty() ? db_path : man.value("host", nlohmann::json::object()).value("db", "");
  if (!db.empty()) {
    if (units.empty())
      units.push_back({man.value("unit", "unknown"), core::Outcome::kInterrupted, reason,
                       fs::absolute(run_dir).string(), res});
    std::vector<RecordedUnit> recorded;
    for (const auto& u : units) {
      const bool named = units.size() == 1 && man.value("unit", "unknown") != "unknown";
      recorded.push_back({named ? man.value("unit", u.serial) : u.serial, u.dir,
                          core::to_string(u.verdict), u.reason, u.results});
    }
    const auto rec = records::record_or_spool(db, run_record(man, recorded), records::outbox_dir());
    if (!rec.spooled.empty())
      throw Error("the record is not in the results database (" + rec.why + "): kept in " +
                  rec.spooled + " until `hilbench sync` sends it");
  }
  return res;
}
}  // namespace

}  // namespace hilbench::bench
