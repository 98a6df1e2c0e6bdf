// hilbench calibrate: a calibration fitted to a CSV of samples, or to a run folder's own files.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <optional>

#include "command.hpp"
#include "hilbench/analysis/attitude.hpp"
#include "hilbench/analysis/calibration.hpp"
#include "hilbench/analysis/field.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::cli {

namespace {

struct Options {
  std::string input, run_dir, method, output, field_ned, date;
  double lat = 0, lon = 0, alt = 0;
  bool force = false;
};

// The samples (and for truth the attitudes) from a CSV or from a run folder: the columns a user
// writes (mx,my,mz) or the run's own (x_gauss..; truth.csv joined on t_s). A row with an empty
// field is refused with its line.
struct Samples {
  std::vector<Eigen::Vector3d> m;
  std::vector<std::array<double, 3>> angles_deg;  // roll, pitch, yaw; empty without them
  std::string from;
};

Samples read_samples(const Options& o, bool need_angles) {
  Samples s;
  const std::string mag_path =
      app::resolve_csv(o.run_dir.empty() ? o.input : o.run_dir + "/mag.csv");
  s.from = mag_path;
  const app::Table t = app::read_csv(mag_path);
  const std::string cx = t.first_of({"mx", "x_gauss"});
  const std::string cy = cx == "mx" ? "my" : "y_gauss", cz = cx == "mx" ? "mz" : "z_gauss";
  // Read in place (no column copies: 10^6 rows are 24 MB of page faults each way).
  const size_t jx = t.column(cx), jy = t.column(cy), jz = t.column(cz), n = t.rows.size();
  // Attitudes: in the same file (roll_deg..), or a run's truth.csv matched to mag.csv by t_s.
  std::vector<double> r, p, y;
  std::vector<char> has_truth(n, 1);
  if (need_angles && o.run_dir.empty()) {
    r = t.values("roll_deg"), p = t.values("pitch_deg"), y = t.values("yaw_deg");
  } else if (need_angles) {
    const app::Table tr = app::read_csv(o.run_dir + "/truth.csv");
    std::map<double, size_t> at;
    const auto tt = tr.values("t_s");
    for (size_t i = 0; i < tt.size(); ++i) at[tt[i]] = i;
    const auto tm = t.values("t_s");
    const auto rr = tr.values("roll_deg"), pp = tr.values("pitch_deg"), yy = tr.values("yaw_deg");
    r.assign(n, NAN), p.assign(n, NAN), y.assign(n, NAN);
    for (size_t i = 0; i < tm.size(); ++i) {
      const auto it = at.find(tm[i]);
      if (it == at.end()) {
        has_truth[i] = 0;  // before the table's first poll or after its last: no truth
        continue;
      }
      r[i] = rr[it->second], p[i] = pp[it->second], y[i] = yy[it->second];
    }
  }
  size_t without_truth = 0;
  s.m.reserve(n);
  if (need_angles) s.angles_deg.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    if (!has_truth[i]) {
      ++without_truth;
      continue;
    }
    const auto row = t.rows[i];
    const Eigen::Vector3d v(row[jx], row[jy], row[jz]);
    if (!v.allFinite())
      throw Error(mag_path + ":" + std::to_string(t.line_of(i)) + ": " + cx + ", " + cy + " or " +
                  cz + " is empty or not a number");
    if (need_angles) {
      if (!std::isfinite(r[i]) || !std::isfinite(p[i]) || !std::isfinite(y[i]))
        throw Error(mag_path + ":" + std::to_string(t.line_of(i)) +
                    ": roll_deg, pitch_deg or yaw_deg is empty (no attitude for this "
                    "sample: --method truth needs one for every row)");
      s.angles_deg.push_back({r[i], p[i], y[i]});
    }
    s.m.push_back(v);
  }
  if (without_truth)
    std::fprintf(stderr, "%zu samples outside the table's polled span (no truth) left out\n",
                 without_truth);
  return s;
}

// The reference field: given (--field-ned, in the data's unit), from WMM2025 at a site and date
// (gauss), or the run's own (gauss); nullopt when none of them is at hand.
struct Reference {
  Eigen::Vector3d h;
  bool gauss;        // the data's unit is known to be gauss (WMM, a run folder)
  std::string from;  // for the messages
};

std::optional<Reference> reference_field(const Options& o) {
  if (!o.field_ned.empty()) {
    double n, e, d;
    char tail = 0;
    if (std::sscanf(o.field_ned.c_str(), "%lf,%lf,%lf%c", &n, &e, &d, &tail) != 3 ||
        !std::isfinite(n) || !std::isfinite(e) || !std::isfinite(d))
      throw std::invalid_argument("--field-ned '" + o.field_ned + "': expected N,E,D (numbers)");
    const Eigen::Vector3d h(n, e, d);
    if (h.norm() == 0) throw std::invalid_argument("--field-ned: the field is zero");
    return Reference{h, false, "--field-ned (the data's unit)"};
  }
  if (!o.date.empty()) {
    const analysis::ReferenceField wmm(app::magnetic_dir());
    const auto f = wmm.at(o.lat, o.lon, o.alt, analysis::fractional_year(o.date));
    const Eigen::Vector3d h = Eigen::Vector3d(f.north_nT, f.east_nT, f.down_nT) * 1e-5;
    return Reference{h, true, "WMM2025 at the site on " + o.date + " (gauss)"};
  }
  if (!o.run_dir.empty()) {
    // The field the run's analysis used (WMM2025 at the GNSS site and the run's date).
    const auto res = bench::load_json_file(o.run_dir + "/results.json");
    if (!res.contains("reference_field")) return std::nullopt;
    const auto& f = res["reference_field"];
    const Eigen::Vector3d h(f.at("north_nT").get<double>(), f.at("east_nT").get<double>(),
                            f.at("down_nT").get<double>());
    return Reference{h * 1e-5, true, "the run's (gauss)"};
  }
  return std::nullopt;
}

int cmd_calibrate(const Options& o) {
  refuse_to_overwrite(o.output, o.force);
  const bool truth = o.method == "truth";
  const std::optional<Reference> ref = reference_field(o);
  if (truth && !ref)
    throw std::invalid_argument(
        o.run_dir.empty()
            ? "--method truth needs --field-ned N,E,D or --lat/--lon/--alt/--date"
            : o.run_dir +
                  "/results.json: no reference_field (the run was not analysed): give "
                  "--field-ned or --lat/--lon/--alt/--date");
  if (ref)
    std::fprintf(stderr, "reference field, %s: N %.5g E %.5g D %.5g, |B| %.5g\n", ref->from.c_str(),
                 ref->h.x(), ref->h.y(), ref->h.z(), ref->h.norm());
  const Samples s = read_samples(o, truth);
  analysis::Calibration c;
  analysis::QualityLimits ql;
  const double expected = ref ? ref->h.norm() : 0;
  if (o.method == "paper") {
    c = analysis::fit_paper(s.m);
  } else if (o.method == "ellipsoid") {
    c = analysis::fit_ellipsoid(s.m, expected);
  } else {
    std::vector<Eigen::Matrix3d> R;
    for (const auto& a : s.angles_deg) R.push_back(analysis::rotation_nb(a[0], a[1], a[2]));
    c = analysis::fit_truth(s.m, R, ref->h);
  }
  // The given field judges every method's radius; the offset's range is known where the unit is:
  // gauss (WMM, a run: half the HMR2300R's +/-2 G, as a run's analysis), else twice the field's
  // magnitude in the data's own unit. With no field, neither gate can be judged.
  ql.expected_field = expected;
  if (ref)
    ql.max_offset = ref->gauss ? analysis::QualityLimits{}.max_offset : 2.0 * expected;
  else
    ql.max_offset = 1e300;
  analysis::evaluate_quality(c, s.m, ql);
  if (!ref)
    std::fprintf(stderr,
                 "no reference field given (--field-ned or --lat/--lon/--alt/--date): the "
                 "radius_vs_expected and offset_in_range gates are not judged\n");
  auto j = analysis::to_json(c);
  j["reference_field"] = ref ? nlohmann::json{{"ned", {ref->h.x(), ref->h.y(), ref->h.z()}},
                                              {"magnitude", expected},
                                              {"from", ref->from}}
                             : nlohmann::json(nullptr);
  std::ofstream out(o.output);
  if (!out) throw Error(o.output + ": cannot write");
  out << j.dump(2) << '\n';
  out.close();
  if (!out) throw Error(o.output + ": write failed");
  int failed = 0;
  for (const auto& g : c.quality)
    if (!g.pass) {
      ++failed;
      std::fprintf(stderr, "quality gate %s failed: %.4g %s (limit %s %.4g)\n", g.name.c_str(),
                   g.value, g.unit.c_str(), g.rule.c_str(), g.limit);
    }
  std::fprintf(stderr, "%s: %zu samples of %s, %zu used, residual %.3f %%; %s\n", o.method.c_str(),
               c.n_samples, s.from.c_str(), c.n_used, c.residual_rms_pct,
               failed ? (std::to_string(failed) + " gate(s) failed").c_str() : "every gate passed");
  return failed ? 1 : 0;
}

class CalibrateCommand final : public Command {
 public:
  explicit CalibrateCommand(CLI::App& app)
      : Command(app, "calibrate",
                "Fit a magnetometer calibration to a CSV of samples or to a run folder; exit 0 "
                "when every quality gate passes, 1 when one fails (the JSON is written, the "
                "failing gates named on stderr), 2 on a usage or input error") {
    auto* in = sub_.add_option("--input", o_.input,
                               "CSV with mx,my,mz or x_gauss,y_gauss,z_gauss (and "
                               "roll_deg,pitch_deg,yaw_deg for truth)")
                   ->check(CLI::ExistingFile);
    auto* run = sub_.add_option("--run", o_.run_dir,
                                "A run folder: its mag.csv, with truth.csv (joined on t_s) and "
                                "the run's reference field for truth")
                    ->check(CLI::ExistingDirectory);
    in->excludes(run);
    sub_.add_option("--method", o_.method, "paper | ellipsoid | truth")
        ->required()
        ->check(CLI::IsMember({"paper", "ellipsoid", "truth"}));
    sub_.add_option("--output", o_.output, "Calibration JSON to write")->required();
    sub_.add_flag("--force", o_.force, "Replace --output if it exists");
    sub_.add_option("--field-ned", o_.field_ned,
                    "Reference field N,E,D in the data's unit: the radius gate of every method, "
                    "the offset gate at twice its magnitude, truth's reference");
    sub_.add_option("--lat", o_.lat, "Site latitude, degrees (truth, with --date)")
        ->check(finite_in(-90, 90));
    sub_.add_option("--lon", o_.lon, "Site longitude, degrees")->check(finite_in(-180, 180));
    sub_.add_option("--alt", o_.alt, "Site height above the ellipsoid, m")
        ->check(finite_in(-1e4, 1e6));
    sub_.add_option("--date", o_.date,
                    "Date YYYY-MM-DD for WMM2025: the field in gauss at --lat/--lon/--alt, for "
                    "every method's radius and offset gates");
  }
  int run() override {
    if (o_.input.empty() && o_.run_dir.empty())
      throw std::invalid_argument("give --input CSV or --run DIR");
    return cmd_calibrate(o_);
  }

 private:
  Options o_;
};

}  // namespace

std::unique_ptr<Command> add_calibrate(CLI::App& app) {
  return std::make_unique<CalibrateCommand>(app);
}

}  // namespace hilbench::cli
