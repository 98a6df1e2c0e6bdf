// Analysis of a run folder: knows nothing of devices, only the files a run leaves.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>

#include "hilbench/analysis/attitude.hpp"
#include "hilbench/analysis/calibration.hpp"
#include "hilbench/analysis/field.hpp"
#include "hilbench/analysis/filter.hpp"
#include "hilbench/analysis/metrics.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/app/memory.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/measurements.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/verdict.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;
using Eigen::Vector3d;

namespace {

nlohmann::json stats_json(const analysis::ErrorStats& e) {
  return {{"mae_pct", e.mae_pct}, {"mae", e.mae}, {"rms", e.rms}, {"max", e.max_abs}, {"n", e.n}};
}

// A roll-axis `rate` step as the table ran it: the stretch of polls at its rate.
struct SpinWindow {
  int line = 0;
  double commanded_dps = 0, t0_s = 0, t1_s = 0, table_dps = 0;  // table_dps: the polls' mean
};
// For each `rate` step on roll, in order, the next stretch of table polls within 1 % (or 0.5 deg/s)
// of its rate that lasts at least 1 s (the ramps up and down are left out). A step the table never
// reached (an aborted run) has none. The windows are in time order and disjoint.
std::vector<SpinWindow> spin_windows(const Profile& p, const app::Table& tab) {
  const size_t jt = tab.column("t_s"), jr = tab.column("roll_rate_dps"), n = tab.rows.size();
  auto t_s = [&](size_t i) { return tab.rows[i][jt]; };
  auto rate_dps = [&](size_t i) { return tab.rows[i][jr]; };
  std::vector<SpinWindow> out;
  size_t from = 0;
  for (const Step& s : p.steps) {
    if (s.kind != Step::Kind::kRate || s.axis != 0 || s.rate_dps == 0) continue;
    const double tol_dps = std::max(0.01 * std::abs(s.rate_dps), 0.5);
    auto at_rate = [&](size_t i) { return std::abs(rate_dps(i) - s.rate_dps) <= tol_dps; };
    for (size_t i = from; i < n;) {
      if (!at_rate(i)) {
        ++i;
        continue;
      }
      size_t j = i;
      double sum = 0;
      while (j < n && at_rate(j)) sum += rate_dps(j++);
      if (t_s(j - 1) - t_s(i) >= 1.0) {
        out.push_back({s.line, s.rate_dps, t_s(i), t_s(j - 1), sum / static_cast<double>(j - i)});
        from = j;
        break;
      }
      i = j;
    }
  }
  return out;
}

// The sample of largest magnitude, sign kept (NaN for none): a signed error's worst case.
void keep_worst(double& worst, double v) {
  if (std::isfinite(v) && !(std::abs(worst) >= std::abs(v))) worst = v;
}

}  // namespace

nlohmann::json analyze_run_dir(const std::string& run_dir, const Profile& profile,
                               const nlohmann::json& manifest) {
  const fs::path dir(run_dir);
  const app::Table table = app::read_csv((dir / "table.csv").string());
  const analysis::ReferenceField wmm(app::magnetic_dir());
  return analyze_unit(
      UnitInput{(dir / "mag.csv").string(), table, read_gnss_site((dir / "gnss.csv").string()), wmm,
                manifest.at("counts")},
      profile, manifest, run_dir);
}

namespace {

// mag.csv's columns: the sample times and fields held for the fits (32 bytes a sample), the
// receipt jitter summed on the way.
struct MagSeries {
  std::vector<double> t_s;
  std::vector<Vector3d> field_gauss;
  double rx_jitter_ms = 0;
};

struct MagColumns {
  size_t t = 0, x = 0, y = 0, z = 0, rx = 0;
  bool has_rx = false;
  void find(const std::vector<std::string>& columns, const std::string& path) {
    app::Table head{columns, {}};
    auto col = [&](const char* name) {
      try {
        return head.column(name);
      } catch (const std::exception& e) {
        throw Error(path + ": " + e.what());
      }
    };
    t = col("t_s"), x = col("x_gauss"), y = col("y_gauss"), z = col("z_gauss");
    has_rx = head.has("t_rx_s");
    if (has_rx) rx = head.column("t_rx_s");
  }
};

// Calls f(i, t_s, field) for each row of mag.csv, i counting from 0.
template <typename F>
void for_each_sample(const std::string& path, F&& f) {
  MagColumns c;
  size_t i = 0;
  app::for_each_row(
      path, [&](const std::vector<std::string>& columns) { c.find(columns, path); },
      [&](std::span<const double> r, int) { f(i++, r[c.t], Vector3d(r[c.x], r[c.y], r[c.z])); });
}

MagSeries read_mag(const std::string& path) {
  MagSeries s;
  MagColumns c;
  const size_t bytes = app::csv_text_bytes(path);  // a .csv.gz's too: its text, not its size
  double sum = 0, sum2 = 0;
  app::for_each_row(
      path,
      [&](const std::vector<std::string>& columns) {
        c.find(columns, path);
        // A row is 40-50 bytes: room for every row (only the pages rows fill are touched).
        s.t_s.reserve(bytes / 32), s.field_gauss.reserve(bytes / 32);
      },
      [&](std::span<const double> r, int line) {
        const double t = r[c.t];
        if (!std::isfinite(t) || (!s.t_s.empty() && !(t > s.t_s.back())))
          throw Error(path + ":" + std::to_string(line) +
                      ": t_s is not a time after the previous row's");
        s.t_s.push_back(t);
        s.field_gauss.emplace_back(r[c.x], r[c.y], r[c.z]);
        if (c.has_rx) {
          // Receipt-time jitter: the spread of each sample's receipt against its place on the
          // device's sample grid (a host that slipped, a USB adapter that batches).
          const double d = (r[c.rx] - t) * 1000;
          sum += d, sum2 += d * d;
        }
      });
  if (c.has_rx && !s.t_s.empty()) {
    const double count = static_cast<double>(s.t_s.size());
    s.rx_jitter_ms = std::sqrt(std::max(0.0, sum2 / count - (sum / count) * (sum / count)));
  }
  return s;
}

// The samples [begin, end) that have a truth at delay_s: those whose t - delay_s the table's polls
// span (a contiguous range: the times increase and the table has no hole).
struct Range {
  size_t begin = 0, end = 0;
  size_t size() const { return end - begin; }
};

// What the analysis takes from the manifest, read in one place: the rest of it only names the
// record (unit, station, ...), copied into results.json as it stands.
struct AnalysisInputs {
  std::optional<std::string> verify_with;      // a calibration file to judge on these samples
  std::optional<Vector3d> gnss_truth_ned_mps;  // the simulated receiver's velocity
  bool compressed = false;                     // the run's CSVs are gzipped
  bool simulated = true;
};

AnalysisInputs analysis_inputs(const nlohmann::json& manifest) {
  AnalysisInputs in;
  if (manifest.contains("verify_with")) in.verify_with = manifest["verify_with"].get<std::string>();
  if (manifest.contains("gnss_truth")) {
    const auto& g = manifest["gnss_truth"];
    in.gnss_truth_ned_mps = Vector3d(g.at("vn_mps").get<double>(), g.at("ve_mps").get<double>(),
                                     g.at("vd_mps").get<double>());
  }
  in.compressed = compressed_csv(manifest);
  in.simulated = manifest.value("mode", "simulated") != "hardware";
  return in;
}

// The reference field at the site: the model's NED field and the same in gauss.
struct Reference {
  std::string model;
  analysis::FieldNed ned;
  Vector3d h_n;  // gauss, north-east-down
};

Reference reference_at(const GnssSite& site, const analysis::ReferenceField& wmm) {
  if (!site.fixes) throw Error("gnss.csv: no valid GNSS fix: the reference field needs the site");
  const auto f = wmm.at(site.lat, site.lon, site.alt_hae, analysis::fractional_year(site.date));
  return {wmm.model_name(), f, Vector3d(f.north_nT, f.east_nT, f.down_nT) * 1e-5};
}

// The truth at the samples, shifted by the sensor's latency against the table: the angles from the
// table's polls, and the reference field in the body frame (h_body = R_nb^T h_n), computed where
// needed, never a per-sample copy. Holds the sample times by reference: range_at and h_body_at
// need them, body_field does not (the filter pass, after the times are freed).
class SampleTruth {
 public:
  SampleTruth(const TableTruth& table, const std::vector<double>& t_s, const Vector3d& h_n)
      : table_(table), t_(t_s), h_n_(h_n) {}
  const TableTruth& table() const { return table_; }
  const Vector3d& h_n() const { return h_n_; }
  Vector3d body_field(const std::array<double, 3>& deg) const {
    return analysis::rotation_nb(deg[0], deg[1], deg[2]).transpose() * h_n_;
  }
  Vector3d h_body_at(size_t i, double delay_s) const {
    std::array<double, 3> deg{};
    table_.angles_at(t_[i] - delay_s, deg);
    return body_field(deg);
  }
  Range range_at(double delay_s) const {
    const size_t n = t_.size();
    std::array<double, 3> deg{};
    Range r{0, n};
    while (r.begin < n && !table_.angles_at(t_[r.begin] - delay_s, deg)) ++r.begin;
    while (r.end > r.begin && !table_.angles_at(t_[r.end - 1] - delay_s, deg)) --r.end;
    if (r.size() < 12)
      throw Error("the table's polls span only " + std::to_string(r.size()) +
                  " of the samples: no truth to fit against");
    return r;
  }
  analysis::Calibration fit_at(const std::vector<Vector3d>& m_all, double delay_s, Range r) const {
    return analysis::fit_truth_field(
        std::span<const Vector3d>(m_all).subspan(r.begin, r.size()),
        [&](size_t k) { return h_body_at(r.begin + k, delay_s); },
        h_body_at(r.begin, delay_s).norm());
  }

 private:
  const TableTruth& table_;
  const std::vector<double>& t_;
  Vector3d h_n_;
};

// Latency of the magnetometer against the table: a first truth fit, then the delay that best
// aligns the calibrated axes with the expected ones (dt: the sample interval).
double estimate_latency_s(const SampleTruth& truth, const MagSeries& mag, double dt) {
  const Range r0 = truth.range_at(0.0);
  const analysis::Calibration cal0 = truth.fit_at(mag.field_gauss, 0.0, r0);
  size_t hint = 0;  // carried over blocks (a block that starts earlier falls back to bisection)
  return analysis::estimate_delay_s(
      r0.size(),
      [&](size_t k0, size_t k1, double* meas, double* expv) {
        std::array<double, 3> deg{};
        for (size_t k = k0; k < k1; ++k) {
          const size_t i = r0.begin + k;
          const Vector3d c = cal0.apply(mag.field_gauss[i]);
          truth.table().angles_at(mag.t_s[i], deg, &hint);
          const Vector3d e = truth.body_field(deg);
          meas[k - k0] = c.x() + c.y() + c.z();
          expv[k - k0] = e.x() + e.y() + e.z();
        }
      },
      dt, 0.25);
}

// The three calibrations: against truth (the one used), the ellipsoid and the paper's, each with
// its quality gates; a fit that fails is an error entry, not the end of the analysis.
struct Fits {
  analysis::Calibration truth;
  nlohmann::json methods;
};

Fits fit_calibrations(const SampleTruth& truth, const std::vector<Vector3d>& m_all, double delay_s,
                      Range ok) {
  analysis::QualityLimits ql;
  ql.expected_field = truth.h_n().norm();
  Fits fits{truth.fit_at(m_all, delay_s, ok), nlohmann::json::object()};
  analysis::evaluate_quality(fits.truth,
                             std::span<const Vector3d>(m_all).subspan(ok.begin, ok.size()), ql);
  fits.methods["truth"] = analysis::to_json(fits.truth);
  try {
    auto c = analysis::fit_ellipsoid(m_all, truth.h_n().norm());
    analysis::evaluate_quality(c, m_all, ql);
    fits.methods["ellipsoid"] = analysis::to_json(c);
  } catch (const std::exception& e) {
    fits.methods["ellipsoid"] = {{"error", e.what()}};
  }
  try {
    auto c = analysis::fit_paper(m_all);
    analysis::QualityLimits qp = ql;
    qp.expected_field = 0;  // the paper scales onto the Y radius, not onto the field
    analysis::evaluate_quality(c, m_all, qp);
    fits.methods["paper"] = analysis::to_json(c);
  } catch (const std::exception& e) {
    fits.methods["paper"] = {{"error", e.what()}};
  }
  return fits;
}

// Second pass: a calibration from an earlier run applied to these samples, judged against truth:
// the vector residual and the |B| error, RMS % of |h_n|. Jump points are excluded as the fits
// exclude them: beyond 3.5 robust sigmas (MAD) of the residual.
std::pair<double, double> verify_calibration(const std::string& path, const SampleTruth& truth,
                                             const MagSeries& mag, double delay_s, Range ok) {
  const analysis::Calibration vc = analysis::calibration_from_json(load_json_file(path));
  const std::vector<Vector3d>& m_all = mag.field_gauss;
  const Vector3d& h_n = truth.h_n();
  std::vector<double> rv;
  rv.reserve(ok.size());
  size_t hint = 0;
  std::array<double, 3> deg{};
  auto residual = [&](size_t i) {
    truth.table().angles_at(mag.t_s[i] - delay_s, deg, &hint);
    return (vc.apply(m_all[i]) - truth.body_field(deg)).norm();
  };
  for (size_t i = ok.begin; i < ok.end; ++i) rv.push_back(residual(i));
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
  };
  const double med = median(rv);
  std::vector<double> dev;
  for (double x : rv) dev.push_back(std::abs(x - med));
  const double cut = med + 3.5 * 1.4826 * median(dev);
  double ss_vec = 0, ss_norm = 0;
  size_t nv = 0;
  for (size_t k = 0; k < rv.size(); ++k)
    if (rv[k] <= cut) {
      const double rn = vc.apply(m_all[ok.begin + k]).norm() - h_n.norm();
      ss_vec += rv[k] * rv[k], ss_norm += rn * rn, ++nv;
    }
  const double d = static_cast<double>(std::max<size_t>(nv, 1));
  return {100 * std::sqrt(ss_vec / d) / h_n.norm(), 100 * std::sqrt(ss_norm / d) / h_n.norm()};
}

// The filter's parameters from each calibrated axis's whole series (a pass over mag.csv each),
// and the gap that restarts it.
struct FilterSetup {
  std::array<analysis::FilterParams, 3> used;
  double gap_s = 0;
};

FilterSetup filter_setup(const std::string& mag_csv, const analysis::Calibration& best,
                         std::span<const double> ts, Range ok) {
  analysis::FilterParams fp;
  fp.model = analysis::Model::kCurrent;
  FilterSetup s;
  for (int k = 0; k < 3; ++k) {
    std::vector<double> z;
    z.reserve(ok.size());
    for_each_sample(mag_csv, [&](size_t i, double, const Vector3d& m) {
      if (i >= ok.begin && i < ok.end) z.push_back(best.apply(m)(k));
    });
    s.used[k] = analysis::estimate_params(ts, std::move(z), fp);
  }
  s.gap_s = fp.gap_factor * std::max(analysis::median_interval(ts), 1e-12);
  return s;
}

// What one pass of the three filters over the samples leaves: every statistic, the spin steps
// (eqs 4-6 and eq 3 while the roll axis spins: the projectile case), and filtered.csv.
struct FilterPass {
  std::vector<analysis::CausalFilter> filters;
  std::array<analysis::ErrorAccumulator, 3> er, ef;  // raw and filtered, per axis
  std::array<double, 3> nees{};
  analysis::ErrorAccumulator er_norm, ef_norm, er_roll, ef_roll;
  analysis::ErrorAccumulator spin_roll_raw, spin_roll_f;
  analysis::ErrorAccumulator heading_raw, heading_cal;  // at the holds
  nlohmann::json spins = nlohmann::json::array();
  double spin_worst_pct = std::nan("");
};

FilterPass filter_pass(const std::string& mag_csv, const SampleTruth& truth,
                       const analysis::Calibration& best, const FilterSetup& setup,
                       const std::vector<SpinWindow>& windows, double delay_s, Range ok,
                       const std::string& filtered_csv) {
  const Vector3d& h_n = truth.h_n();
  FilterPass fpass;
  for (int k = 0; k < 3; ++k) fpass.filters.emplace_back(setup.used[k], setup.gap_s);
  auto& filters = fpass.filters;
  auto &er = fpass.er, &ef = fpass.ef;
  auto& nees = fpass.nees;
  auto &er_norm = fpass.er_norm, &ef_norm = fpass.ef_norm;
  auto &er_roll = fpass.er_roll, &ef_roll = fpass.ef_roll;
  auto &spin_roll_raw_acc = fpass.spin_roll_raw, &spin_roll_f_acc = fpass.spin_roll_f;
  auto &heading_raw_acc = fpass.heading_raw, &heading_cal_acc = fpass.heading_cal;
  auto& spins = fpass.spins;
  auto& spin_worst_pct = fpass.spin_worst_pct;
  std::array<double, 3> last_x{}, last_var{};
  bool have_last = false;
  size_t w_at = 0;
  std::vector<double> st, sy, sz;  // the samples of the window being passed through
  auto close_window = [&] {
    const SpinWindow& w = windows[w_at++];
    if (st.size() >= 10) {
      const double mag_dps = analysis::spin_rate_dps(st, sy, sz);
      const double error_pct = 100 * (mag_dps - w.table_dps) / w.table_dps;
      keep_worst(spin_worst_pct, error_pct);
      spins.push_back({{"line", w.line},
                       {"commanded_dps", w.commanded_dps},
                       {"table_dps", w.table_dps},
                       {"magnetometer_dps", mag_dps},
                       {"error_pct", error_pct},
                       {"vs_commanded_pct", 100 * (mag_dps - w.commanded_dps) / w.commanded_dps},
                       {"t_start_s", w.t0_s},
                       {"t_end_s", w.t1_s},
                       {"samples", st.size()}});
    }
    st.clear(), sy.clear(), sz.clear();
  };
  // filtered.csv: the filter's output per sample and what it is judged by, a row at a time. Not
  // its input: the calibrated samples are mag.csv through calibration.json (the plots do that), a
  // third of the file.
  const int g = kEstimateGaussDecimals, d = kEstimateDegDecimals;
  app::CsvWriter out(
      filtered_csv,
      {"t_s", "x_filtered", "y_filtered", "z_filtered", "x_expected", "y_expected", "z_expected",
       "x_rejected", "y_rejected", "z_rejected", "roll_truth_deg", "roll_raw_deg",
       "roll_filtered_deg", "held", "heading_error_raw_deg", "heading_error_cal_deg"},
      {kTimeDecimals, g, g, g, g, g, g, 0, 0, 0, kDegDecimals, d, d, 0, d, d});
  size_t hint = 0;
  std::array<double, 3> deg{};
  for_each_sample(mag_csv, [&](size_t i, double t_s, const Vector3d& m) {
    if (i < ok.begin || i >= ok.end) return;
    const Vector3d c = best.apply(m);
    bool held = false;
    truth.table().angles_at(t_s - delay_s, deg, &hint, &held);
    // A compass's heading from the reading as sent and as calibrated, tilt from truth.
    const double heading_raw = analysis::heading_error_deg(m, deg[0], deg[1], deg[2], h_n);
    const double heading_cal = analysis::heading_error_deg(c, deg[0], deg[1], deg[2], h_n);
    if (held) {
      heading_raw_acc.add(heading_raw, 0.0);
      heading_cal_acc.add(heading_cal, 0.0);
    }
    const Vector3d e = truth.body_field(deg);
    std::array<double, 3> x{}, var{};
    std::array<bool, 3> rejected{};
    for (int k = 0; k < 3; ++k) {
      const analysis::CausalFilter::Output o = filters[k].update(t_s, c(k));
      if (o.valid) {
        x[k] = o.x, var[k] = o.var;
      } else if (have_last) {  // no estimate (cannot happen with finite input): the last one
        x[k] = last_x[k], var[k] = last_var[k];
      } else {
        throw Error("filter: no estimate at the first sample");
      }
      rejected[k] = o.rejected;
      er[k].add(c(k), e(k));
      ef[k].add(x[k], e(k));
      // NEES of the filtered value against the expected field (truth known on the bench): ~1
      // when the filter's variance is honest; NIS the same for the innovations.
      nees[k] += std::pow(x[k] - e(k), 2) / var[k];
    }
    last_x = x, last_var = var, have_last = true;
    const Vector3d fv(x[0], x[1], x[2]);
    er_norm.add(c.norm(), h_n.norm());
    ef_norm.add(fv.norm(), h_n.norm());
    const double roll_raw = analysis::roll_from_field(c, h_n, deg[1], deg[2]);
    const double roll_f = analysis::roll_from_field(fv, h_n, deg[1], deg[2]);
    er_roll.add(analysis::wrap_deg(roll_raw - deg[0]), 0.0);
    ef_roll.add(analysis::wrap_deg(roll_f - deg[0]), 0.0);
    const double t_table_s = t_s - delay_s;  // on the table's time, as the truth is
    while (w_at < windows.size() && t_table_s > windows[w_at].t1_s) close_window();
    if (w_at < windows.size() && t_table_s >= windows[w_at].t0_s) {
      st.push_back(t_s), sy.push_back(c(1)), sz.push_back(c(2));
      spin_roll_raw_acc.add(analysis::wrap_deg(roll_raw - deg[0]), 0.0);
      spin_roll_f_acc.add(analysis::wrap_deg(roll_f - deg[0]), 0.0);
    }
    out.row({t_s, x[0], x[1], x[2], e(0), e(1), e(2), double(rejected[0]), double(rejected[1]),
             double(rejected[2]), deg[0], roll_raw, roll_f, double(held), heading_raw,
             heading_cal});
  });
  while (w_at < windows.size()) close_window();
  out.close();
  return fpass;
}

// Per axis: raw and filtered errors, the filter's parameters and consistency; and their means
// over the three axes.
struct AxesSummary {
  nlohmann::json json = nlohmann::json::object();
  double mae_raw_sum = 0, mae_f_sum = 0, nis_sum = 0, nees_sum = 0;
  size_t rejected = 0;
};

AxesSummary summarise_axes(const FilterPass& fpass, const FilterSetup& setup, Range ok) {
  AxesSummary s;
  const char* an[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const auto e_raw = fpass.er[k].stats(), e_f = fpass.ef[k].stats();
    const analysis::CausalFilter& f = fpass.filters[k];
    s.mae_raw_sum += e_raw.mae_pct;
    s.mae_f_sum += e_f.mae_pct;
    s.rejected += f.rejected();
    const double mean_nees = fpass.nees[k] / static_cast<double>(ok.size());
    s.nis_sum += f.mean_nis();
    s.nees_sum += mean_nees;
    s.json[an[k]] = {{"raw", stats_json(e_raw)},           {"filtered", stats_json(e_f)},
                     {"sigma", setup.used[k].sigma},       {"a_max", setup.used[k].a_max},
                     {"alpha_hz", setup.used[k].alpha_hz}, {"rejected", f.rejected()},
                     {"mean_nis", f.mean_nis()},           {"mean_nees", mean_nees}};
  }
  return s;
}

// Eq 2: flight-path pitch and heading from the receiver's velocity, against the velocity the
// simulated receiver moves at (simulated runs; a real one has no truth to compare with). Null JSON
// when there is nothing to check.
struct PathCheck {
  nlohmann::json json;
  double pitch_worst_deg = std::nan(""), heading_worst_deg = std::nan("");
};

PathCheck check_gnss_path(const std::optional<Vector3d>& truth_ned_mps, const GnssSite& site) {
  PathCheck pc;
  if (!truth_ned_mps || site.track.size() < 2) return pc;
  const double vn = truth_ned_mps->x(), ve = truth_ned_mps->y(), vd = truth_ned_mps->z();
  if (!(std::hypot(vn, ve) >= 0.5)) return pc;  // slower, and a heading means little
  // NMEA has no vertical velocity: the slope of the fixes' heights (constant velocity).
  std::vector<double> fix_t_s, fix_alt_m;
  for (const auto& p : site.track) fix_t_s.push_back(p.t_s), fix_alt_m.push_back(p.alt_hae_m);
  const double slope_mps = analysis::least_squares_slope(fix_t_s, fix_alt_m);
  const double vd_heights = std::isfinite(slope_mps) ? -slope_mps : 0;
  const auto truth = analysis::flight_path_from_velocity(vn, ve, vd);
  for (const auto& p : site.track) {
    const auto path = analysis::flight_path_from_velocity(
        p.vn_mps, p.ve_mps, std::isfinite(p.vd_mps) ? p.vd_mps : vd_heights);
    keep_worst(pc.pitch_worst_deg, path.pitch_deg - truth.pitch_deg);
    keep_worst(pc.heading_worst_deg, analysis::wrap_deg(path.heading_deg - truth.heading_deg));
  }
  pc.json = {
      {"truth_pitch_deg", truth.pitch_deg},         {"truth_heading_deg", truth.heading_deg},
      {"vd_from_heights_mps", vd_heights},          {"fixes", site.track.size()},
      {"path_pitch_error_deg", pc.pitch_worst_deg}, {"heading_error_deg", pc.heading_worst_deg}};
  return pc;
}

// A measurement with its unit from the registry (measurements.hpp): one name, one unit everywhere.
Measurement measured(const char* name, double value) {
  const MeasurementInfo* info = find_measurement(name);
  if (!info) throw std::logic_error(std::string("measurement '") + name + "' is not registered");
  return Measurement{name, value, std::string(info->unit)};
}

}  // namespace

nlohmann::json analyze_unit(const UnitInput& in, const Profile& profile,
                            const nlohmann::json& manifest, const std::string& out_dir) {
  // ---- inputs: the table's polls, the samples (held for the fits), the site's field
  const fs::path dir(out_dir);
  const AnalysisInputs inputs = analysis_inputs(manifest);
  const app::Table& tab = in.table;
  if (tab.rows.size() < 10)
    throw Error("table.csv: only " + std::to_string(tab.rows.size()) + " table polls");
  const TableTruth table_truth(tab);
  MagSeries mag = read_mag(in.mag_csv);
  if (mag.t_s.size() < 100)
    throw Error("mag.csv: only " + std::to_string(mag.t_s.size()) + " samples");
  const GnssSite& site = in.site;
  const Reference ref = reference_at(site, in.field);
  const Vector3d& h_n = ref.h_n;
  const size_t n = mag.t_s.size();
  const double t_first_s = mag.t_s.front(), t_last_s = mag.t_s.back();
  const SampleTruth truth(table_truth, mag.t_s, h_n);
  const double rate_hz = in.rate_hz > 0 ? in.rate_hz : profile.mag.rate_hz;

  // ---- latency, calibrations, the verify pass: the samples in memory
  const double delay_s = estimate_latency_s(truth, mag, 1.0 / rate_hz);
  const Range ok = truth.range_at(delay_s);
  const Fits fits = fit_calibrations(truth, mag.field_gauss, delay_s, ok);
  const analysis::Calibration& best = fits.truth;
  std::optional<std::pair<double, double>> verify;  // vector residual, |B| error: RMS % of |h_n|
  if (inputs.verify_with) verify = verify_calibration(*inputs.verify_with, truth, mag, delay_s, ok);
  nlohmann::json cal_json = analysis::to_json(best);
  cal_json["reference_field_gauss"] = {h_n.x(), h_n.y(), h_n.z()};
  write_json(dir / "calibration.json", cal_json);
  // The fits are done with the fields: the filter's stages read mag.csv again, a pass each.
  std::vector<Vector3d>().swap(mag.field_gauss);
  app::release_freed_memory();

  // ---- the filter on each calibrated axis, compared with the expected body field from truth
  const FilterSetup setup = filter_setup(
      in.mag_csv, best, std::span<const double>(mag.t_s).subspan(ok.begin, ok.size()), ok);
  // The times are done with too: the filter pass reads them from mag.csv with the fields.
  std::vector<double>().swap(mag.t_s);
  const FilterPass fpass =
      filter_pass(in.mag_csv, truth, best, setup, spin_windows(profile, tab), delay_s, ok,
                  derived_csv(dir.string(), "filtered.csv", inputs.compressed));
  const AxesSummary axes = summarise_axes(fpass, setup, ok);
  const auto er_roll_stats = fpass.er_roll.stats(), ef_roll_stats = fpass.ef_roll.stats();
  const auto spin_roll_raw_stats = fpass.spin_roll_raw.stats();
  const auto spin_roll_f_stats = fpass.spin_roll_f.stats();
  const auto er_norm_stats = fpass.er_norm.stats(), ef_norm_stats = fpass.ef_norm.stats();
  const auto heading_raw_stats = fpass.heading_raw.stats(),
             heading_cal_stats = fpass.heading_cal.stats();
  const PathCheck path = check_gnss_path(inputs.gnss_truth_ned_mps, site);

  // ---- measurements and verdict
  const double duration_s = t_last_s - t_first_s;
  const auto& counts = in.counts;
  // Samples lost: the places on the device's sample grid (mag.csv's t_s, fitted to the receipt
  // times at the unit's rate) between its first and last sample that no sample filled. The same
  // rule in simulated and hardware runs; a frame torn or failing its checks leaves a place empty.
  const double lost =
      std::max(0.0, std::round((t_last_s - t_first_s) * rate_hz) + 1 - static_cast<double>(n));
  std::vector<Measurement> ms = {
      measured("mag_mae_raw_pct", axes.mae_raw_sum / 3),
      measured("mag_mae_filtered_pct", axes.mae_f_sum / 3),
      measured("filter_improvement", axes.mae_f_sum > 0 ? axes.mae_raw_sum / axes.mae_f_sum : 0),
      measured("field_norm_mae_filtered_pct", ef_norm_stats.mae_pct),
      measured("roll_rms_raw_deg", er_roll_stats.rms),
      measured("roll_rms_filtered_deg", ef_roll_stats.rms),
      measured("cal_residual_rms_pct", best.residual_rms_pct),
      measured("cal_sphere_coverage", best.quality.empty() ? 0 : best.quality[0].value),
      measured("hard_iron_gauss", best.offset.norm()),
      measured("misalignment_max_deg",
               best.misalignment_deg ? best.misalignment_deg->cwiseAbs().maxCoeff() : 0),
      measured("mag_rate_hz", static_cast<double>(n - 1) / duration_s),
      measured("mag_dropped_bytes", counts.at("mag_dropped_bytes").get<double>()),
      measured("mag_samples", static_cast<double>(n)),
      measured("mag_samples_lost", lost),
      measured("filter_rejected", static_cast<double>(axes.rejected)),
      measured("filter_nis_mean", axes.nis_sum / 3),
      measured("filter_nees_mean", axes.nees_sum / 3),
      measured("gnss_fixes", static_cast<double>(site.fixes)),
      measured("mag_latency_ms", delay_s * 1000),
      measured("mag_rx_jitter_ms", mag.rx_jitter_ms),
  };
  if (!fpass.spins.empty()) {
    ms.push_back(measured("spin_rate_error_pct", fpass.spin_worst_pct));
    ms.push_back(measured("spin_roll_rms_deg", spin_roll_f_stats.rms));
  }
  if (heading_cal_stats.n > 0) {
    ms.push_back(measured("heading_error_raw_deg", heading_raw_stats.rms));
    ms.push_back(measured("heading_error_cal_deg", heading_cal_stats.rms));
    ms.push_back(measured("heading_error_raw_max_deg", heading_raw_stats.max_abs));
    ms.push_back(measured("heading_error_cal_max_deg", heading_cal_stats.max_abs));
  }
  if (!path.json.is_null()) {
    ms.push_back(measured("path_pitch_error_deg", path.pitch_worst_deg));
    ms.push_back(measured("heading_error_deg", path.heading_worst_deg));
  }
  if (verify) {
    ms.push_back(measured("verify_residual_rms_pct", verify->first));
    ms.push_back(measured("verify_norm_error_rms_pct", verify->second));
  }
  const Judgement judged = judge(ms, profile, best, inputs.simulated);

  // ---- results.json
  nlohmann::json res;
  res["verdict"] = core::name(judged.verdict);
  res["reason"] = judged.reason;
  for (const char* k :
       {"schema_version", "unit", "station", "operator", "code_version", "seed", "profile", "mode"})
    if (manifest.contains(k)) res[k] = manifest[k];
  res["measurements"] = judged.measurements;
  if (!judged.unmatched.empty()) res["unmatched_limits"] = judged.unmatched;
  if (!judged.not_applied.empty()) res["limits_not_applied"] = judged.not_applied;
  const analysis::FieldNed& f = ref.ned;
  res["reference_field"] = {
      {"model", ref.model},        {"lat_deg", site.lat},  {"lon_deg", site.lon},
      {"alt_hae_m", site.alt_hae}, {"date", site.date},    {"north_nT", f.north_nT},
      {"east_nT", f.east_nT},      {"down_nT", f.down_nT}, {"total_nT", f.total_nT()}};
  res["calibration"] = {{"best", best.method}, {"methods", fits.methods}, {"gates", judged.gates}};
  res["filter"] = {
      {"model", "current"},
      {"axes", axes.json},
      {"field_norm", {{"raw", stats_json(er_norm_stats)}, {"filtered", stats_json(ef_norm_stats)}}},
      {"roll_deg", {{"raw", stats_json(er_roll_stats)}, {"filtered", stats_json(ef_roll_stats)}}},
      {"latency_s", delay_s}};
  if (heading_cal_stats.n > 0)
    res["heading_deg"] = {{"held_samples", heading_cal_stats.n},
                          {"raw", stats_json(heading_raw_stats)},
                          {"calibrated", stats_json(heading_cal_stats)}};
  if (!fpass.spins.empty())
    res["spin"] = {
        {"steps", fpass.spins},
        {"roll_deg",
         {{"raw", stats_json(spin_roll_raw_stats)}, {"filtered", stats_json(spin_roll_f_stats)}}}};
  if (!path.json.is_null()) res["gnss_path"] = path.json;
  write_json(dir / "results.json", res);
  return res;
}

}  // namespace hilbench::bench
