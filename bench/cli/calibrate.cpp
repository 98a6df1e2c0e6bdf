// hilbench calibrate: a calibration fitted to a CSV of samples.
#include <cstdio>
#include <fstream>

#include "command.hpp"
#include "hilbench/analysis/attitude.hpp"
#include "hilbench/analysis/calibration.hpp"
#include "hilbench/analysis/field.hpp"
#include "hilbench/core/csv.hpp"
#include "hilbench/core/paths.hpp"

namespace hilbench::cli {

namespace {

int cmd_calibrate(const std::string& input, const std::string& method, const std::string& output,
                  const std::string& field_ned, double lat, double lon, double alt,
                  const std::string& date) {
  const core::Table t = core::read_csv(input);
  const auto mx = t.values("mx"), my = t.values("my"), mz = t.values("mz");
  std::vector<Eigen::Vector3d> m;
  for (size_t i = 0; i < mx.size(); ++i) {
    const Eigen::Vector3d v(mx[i], my[i], mz[i]);
    if (!v.allFinite())
      throw std::runtime_error(input + ": row " + std::to_string(i + 2) +
                               ": mx, my or mz is empty or NaN");
    m.push_back(v);
  }
  analysis::Calibration c;
  analysis::QualityLimits ql;
  if (method == "paper") {
    c = analysis::fit_paper(m);
  } else if (method == "ellipsoid") {
    c = analysis::fit_ellipsoid(m, 0);
  } else {
    Eigen::Vector3d h;
    if (!field_ned.empty()) {
      double n, e, d;
      if (std::sscanf(field_ned.c_str(), "%lf,%lf,%lf", &n, &e, &d) != 3)
        throw std::runtime_error("--field-ned: expected N,E,D");
      h = Eigen::Vector3d(n, e, d);
    } else if (!date.empty()) {
      const analysis::ReferenceField wmm(core::magnetic_dir());
      const auto f = wmm.at(lat, lon, alt, analysis::fractional_year(date));
      h = Eigen::Vector3d(f.north_nT, f.east_nT, f.down_nT) * 1e-5;
      std::fprintf(stderr, "reference field (WMM2025, gauss): N %.5f E %.5f D %.5f\n", h.x(), h.y(),
                   h.z());
    } else {
      throw std::runtime_error(
          "--method truth needs --field-ned N,E,D or --lat/--lon/--alt/--date");
    }
    const auto r = t.values("roll_deg"), p = t.values("pitch_deg"), y = t.values("yaw_deg");
    std::vector<Eigen::Matrix3d> R;
    for (size_t i = 0; i < r.size(); ++i) R.push_back(analysis::rotation_nb(r[i], p[i], y[i]));
    c = analysis::fit_truth(m, R, h);
    ql.expected_field = h.norm();
  }
  ql.max_offset = 1e300;  // unit unknown here: no range gate
  analysis::evaluate_quality(c, m, ql);
  const auto j = analysis::to_json(c);
  std::ofstream o(output);
  if (!o) throw std::runtime_error(output + ": cannot write");
  o << j.dump(2) << '\n';
  for (const auto& g : c.quality)
    if (!g.pass)
      std::fprintf(stderr, "quality gate %s failed: %.4g %s (limit %s %.4g)\n", g.name.c_str(),
                   g.value, g.unit.c_str(), g.rule.c_str(), g.limit);
  std::fprintf(stderr, "%s: %zu samples, %zu used, residual %.3f %%\n", method.c_str(), c.n_samples,
               c.n_used, c.residual_rms_pct);
  return 0;
}

class CalibrateCommand final : public Command {
 public:
  explicit CalibrateCommand(CLI::App& app)
      : Command(app, "calibrate", "Fit a magnetometer calibration to a CSV of samples (mx,my,mz)") {
    sub_.add_option("--input", input_,
                    "CSV with mx,my,mz (and roll_deg,pitch_deg,yaw_deg for truth)")
        ->required()
        ->check(CLI::ExistingFile);
    sub_.add_option("--method", method_, "paper | ellipsoid | truth")
        ->required()
        ->check(CLI::IsMember({"paper", "ellipsoid", "truth"}));
    sub_.add_option("--output", output_, "Calibration JSON to write")->required();
    sub_.add_option("--field-ned", field_ned_, "Reference field N,E,D in the data's unit (truth)");
    sub_.add_option("--lat", lat_, "Site latitude, degrees (truth, with --date)")
        ->check(finite_in(-90, 90));
    sub_.add_option("--lon", lon_, "Site longitude, degrees")->check(finite_in(-180, 180));
    sub_.add_option("--alt", alt_, "Site height above the ellipsoid, m")
        ->check(finite_in(-1e4, 1e6));
    sub_.add_option("--date", date_, "Date YYYY-MM-DD for WMM2025 (gives the field in gauss)");
  }
  int run() override {
    return cmd_calibrate(input_, method_, output_, field_ned_, lat_, lon_, alt_, date_);
  }

 private:
  std::string input_, method_, output_, field_ned_, date_;
  double lat_ = 0, lon_ = 0, alt_ = 0;
};

}  // namespace

std::unique_ptr<Command> add_calibrate(CLI::App& app) {
  return std::make_unique<CalibrateCommand>(app);
}

}  // namespace hilbench::cli
