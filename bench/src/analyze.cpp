// Analysis of a run folder: knows nothing of devices, only the files a run leaves.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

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
using Eigen::Matrix3d;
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
  return analyze_unit(UnitInput{(dir / "mag.csv").string(), table,
                                read_gnss_site((dir / "gnss.csv").string()), manifest.at("counts")},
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

}  // namespace

nlohmann::json analyze_unit(const UnitInput& in, const Profile& profile,
                            const nlohmann::json& manifest, const std::string& out_dir) {
  const fs::path dir(out_dir);
  const app::Table& tab = in.table;
  if (tab.rows.size() < 10)
    throw Error("table.csv: only " + std::to_string(tab.rows.size()) + " table polls");
  const TableTruth table_truth(tab);
  MagSeries mag = read_mag(in.mag_csv);
  if (mag.t_s.size() < 100)
    throw Error("mag.csv: only " + std::to_string(mag.t_s.size()) + " samples");
  const GnssSite& site = in.site;
  if (!site.fixes) throw Error("gnss.csv: no valid GNSS fix: the reference field needs the site");
  const analysis::ReferenceField wmm(app::magnetic_dir());
  const auto f = wmm.at(site.lat, site.lon, site.alt_hae, analysis::fractional_year(site.date));
  const Vector3d h_n = Vector3d(f.north_nT, f.east_nT, f.down_nT) * 1e-5;  // gauss

  const std::vector<double>& t = mag.t_s;
  const size_t n = t.size();
  const double t_first_s = t.front(), t_last_s = t.back();
  std::vector<Vector3d>& m_all = mag.field_gauss;

  // Truth at the samples, shifted by the sensor's latency against the table (estimated below): the
  // angles, and the reference field in the body frame (h_body = R_nb^T h_n), computed where needed.
  auto body_field = [&](const std::array<double, 3>& deg) -> Vector3d {
    return analysis::rotation_nb(deg[0], deg[1], deg[2]).transpose() * h_n;
  };
  auto h_body_at = [&](size_t i, double delay_s) {
    std::array<double, 3> deg{};
    table_truth.angles_at(t[i] - delay_s, deg);
    return body_field(deg);
  };
  auto range_at = [&](double delay_s) {
    std::array<double, 3> deg{};
    Range r{0, n};
    while (r.begin < n && !table_truth.angles_at(t[r.begin] - delay_s, deg)) ++r.begin;
    while (r.end > r.begin && !table_truth.angles_at(t[r.end - 1] - delay_s, deg)) --r.end;
    if (r.size() < 12)
      throw Error("the table's polls span only " + std::to_string(r.size()) +
                  " of the samples: no truth to fit against");
    return r;
  };

  analysis::QualityLimits ql;
  ql.expected_field = h_n.norm();
  auto fit_truth_at = [&](double delay_s, Range r) {
    return analysis::fit_truth_field(
        std::span<const Vector3d>(m_all).subspan(r.begin, r.size()),
        [&](size_t k) { return h_body_at(r.begin + k, delay_s); },
        h_body_at(r.begin, delay_s).norm());
  };
  // Latency of the magnetometer against the table: a first truth fit, then the delay that best
  // aligns the calibrated x axis with the expected one; refit at that delay.
  double delay_s = 0;
  {
    const Range r0 = range_at(0.0);
    const analysis::Calibration cal0 = fit_truth_at(0.0, r0);
    const double dt = 1.0 / (in.rate_hz > 0 ? in.rate_hz : profile.mag.rate_hz);
    size_t hint = 0;  // carried over blocks (a block that starts earlier falls back to bisection)
    delay_s = analysis::estimate_delay_s(
        r0.size(),
        [&](size_t k0, size_t k1, double* meas, double* expv) {
          std::array<double, 3> deg{};
          for (size_t k = k0; k < k1; ++k) {
            const size_t i = r0.begin + k;
            const Vector3d c = cal0.apply(m_all[i]);
            table_truth.angles_at(t[i], deg, &hint);
            const Vector3d e = body_field(deg);
            meas[k - k0] = c.x() + c.y() + c.z();
            expv[k - k0] = e.x() + e.y() + e.z();
          }
        },
        dt, 0.25);
  }
  const Range ok = range_at(delay_s);
  auto cal_truth = fit_truth_at(delay_s, ok);
  analysis::evaluate_quality(cal_truth,
                             std::span<const Vector3d>(m_all).subspan(ok.begin, ok.size()), ql);

  nlohmann::json methods;
  methods["truth"] = analysis::to_json(cal_truth);
  try {
    auto c = analysis::fit_ellipsoid(m_all, h_n.norm());
    analysis::evaluate_quality(c, m_all, ql);
    methods["ellipsoid"] = analysis::to_json(c);
  } catch (const std::exception& e) {
    methods["ellipsoid"] = {{"error", e.what()}};
  }
  try {
    auto c = analysis::fit_paper(m_all);
    analysis::QualityLimits qp = ql;
    qp.expected_field = 0;  // the paper scales onto the Y radius, not onto the field
    analysis::evaluate_quality(c, m_all, qp);
    methods["paper"] = analysis::to_json(c);
  } catch (const std::exception& e) {
    methods["paper"] = {{"error", e.what()}};
  }
  const analysis::Calibration& best = cal_truth;
  // Second pass: a calibration from an earlier run applied to these samples, judged against truth.
  std::optional<std::pair<double, double>> verify;  // vector residual, |B| error: RMS % of |h_n|
  if (manifest.contains("verify_with")) {
    const std::string vpath = manifest["verify_with"].get<std::string>();
    const analysis::Calibration vc = analysis::calibration_from_json(load_json_file(vpath));
    // Jump points are excluded as the fits exclude them: beyond 3.5 robust sigmas (MAD) of the
    // residual.
    std::vector<double> rv;
    rv.reserve(ok.size());
    size_t hint = 0;
    std::array<double, 3> deg{};
    auto residual = [&](size_t i) {
      table_truth.angles_at(t[i] - delay_s, deg, &hint);
      return (vc.apply(m_all[i]) - body_field(deg)).norm();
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
    verify = std::make_pair(100 * std::sqrt(ss_vec / d) / h_n.norm(),
                            100 * std::sqrt(ss_norm / d) / h_n.norm());
  }
  nlohmann::json cal_json = analysis::to_json(best);
  cal_json["reference_field_gauss"] = {h_n.x(), h_n.y(), h_n.z()};
  write_json(dir / "calibration.json", cal_json);
  // The fits are done with the fields: the filter's stages read mag.csv again, a pass each.
  std::vector<Vector3d>().swap(m_all);
  app::release_freed_memory();

  // ---- filter each calibrated axis; compare with the expected body field from truth
  const std::span<const double> ts = std::span<const double>(t).subspan(ok.begin, ok.size());
  analysis::FilterParams fp;
  fp.model = analysis::Model::kCurrent;
  std::array<analysis::FilterParams, 3> used;
  for (int k = 0; k < 3; ++k) {  // the parameters from each axis's whole series, one at a time
    std::vector<double> z;
    z.reserve(ok.size());
    for_each_sample(in.mag_csv, [&](size_t i, double, const Vector3d& m) {
      if (i >= ok.begin && i < ok.end) z.push_back(best.apply(m)(k));
    });
    used[k] = analysis::estimate_params(ts, std::move(z), fp);
  }
  const double gap_s = fp.gap_factor * std::max(analysis::median_interval(ts), 1e-12);
  std::vector<double>().swap(mag.t_s);

  // One pass over the samples: the three filters, every statistic and filtered.csv, row by row.
  std::vector<analysis::CausalFilter> filters;
  for (int k = 0; k < 3; ++k) filters.emplace_back(used[k], gap_s);
  std::array<analysis::ErrorAccumulator, 3> er, ef;
  std::array<double, 3> nees{}, last_x{}, last_var{};
  bool have_last = false;
  analysis::ErrorAccumulator er_norm, ef_norm, er_roll, ef_roll;
  analysis::ErrorAccumulator spin_roll_raw_acc, spin_roll_f_acc;
  analysis::ErrorAccumulator heading_raw_acc, heading_cal_acc;  // at the holds
  // ---- eqs 4-6 (spin rate) and eq 3 (roll) while the roll axis spins: the projectile case
  nlohmann::json spins = nlohmann::json::array();
  double spin_worst_pct = std::nan("");
  const std::vector<SpinWindow> windows = spin_windows(profile, tab);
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
  {  // filtered.csv: the filter's output per sample and what it is judged by, a row at a time.
    // Not its input: the calibrated samples are mag.csv through calibration.json (the plots do
    // that), a third of the file. Compressed as the manifest says the run's CSVs are.
    const int g = kEstimateGaussDecimals, d = kEstimateDegDecimals;
    app::CsvWriter out(
        derived_csv(dir.string(), "filtered.csv", compressed_csv(manifest)),
        {"t_s", "x_filtered", "y_filtered", "z_filtered", "x_expected", "y_expected", "z_expected",
         "x_rejected", "y_rejected", "z_rejected", "roll_truth_deg", "roll_raw_deg",
         "roll_filtered_deg", "held", "heading_error_raw_deg", "heading_error_cal_deg"},
        {kTimeDecimals, g, g, g, g, g, g, 0, 0, 0, kDegDecimals, d, d, 0, d, d});
    size_t hint = 0;
    std::array<double, 3> deg{};
    for_each_sample(in.mag_csv, [&](size_t i, double t_s, const Vector3d& m) {
      if (i < ok.begin || i >= ok.end) return;
      const Vector3d c = best.apply(m);
      bool held = false;
      table_truth.angles_at(t_s - delay_s, deg, &hint, &held);
      // A compass's heading from the reading as sent and as calibrated, tilt from truth.
      const double heading_raw = analysis::heading_error_deg(m, deg[0], deg[1], deg[2], h_n);
      const double heading_cal = analysis::heading_error_deg(c, deg[0], deg[1], deg[2], h_n);
      if (held) {
        heading_raw_acc.add(heading_raw, 0.0);
        heading_cal_acc.add(heading_cal, 0.0);
      }
      const Vector3d e = body_field(deg);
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
  }
  nlohmann::json axes_json = nlohmann::json::object();
  double mae_raw_sum = 0, mae_f_sum = 0, nis_sum = 0, nees_sum = 0;
  size_t rejected = 0;
  const char* an[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const auto e_raw = er[k].stats(), e_f = ef[k].stats();
    mae_raw_sum += e_raw.mae_pct;
    mae_f_sum += e_f.mae_pct;
    rejected += filters[k].rejected();
    const double mean_nees = nees[k] / static_cast<double>(ok.size());
    nis_sum += filters[k].mean_nis();
    nees_sum += mean_nees;
    axes_json[an[k]] = {{"raw", stats_json(e_raw)},
                        {"filtered", stats_json(e_f)},
                        {"sigma", used[k].sigma},
                        {"a_max", used[k].a_max},
                        {"alpha_hz", used[k].alpha_hz},
                        {"rejected", filters[k].rejected()},
                        {"mean_nis", filters[k].mean_nis()},
                        {"mean_nees", mean_nees}};
  }
  const auto er_roll_stats = er_roll.stats(), ef_roll_stats = ef_roll.stats();
  const auto spin_roll_raw_stats = spin_roll_raw_acc.stats();
  const auto spin_roll_f_stats = spin_roll_f_acc.stats();
  const auto er_norm_stats = er_norm.stats(), ef_norm_stats = ef_norm.stats();

  // ---- eq 2: flight-path pitch and heading from the receiver's velocity, against the velocity
  // the simulated receiver moves at (simulated runs; a real one has no truth to compare with).
  nlohmann::json path_json;
  double path_pitch_worst_deg = std::nan(""), heading_worst_deg = std::nan("");
  if (manifest.contains("gnss_truth") && site.track.size() >= 2) {
    const auto& g = manifest["gnss_truth"];
    const double vn = g.at("vn_mps"), ve = g.at("ve_mps"), vd = g.at("vd_mps");
    if (std::hypot(vn, ve) >= 0.5) {  // slower, and a heading means little
      // NMEA has no vertical velocity: the slope of the fixes' heights (constant velocity).
      std::vector<double> fix_t_s, fix_alt_m;
      for (const auto& p : site.track) fix_t_s.push_back(p.t_s), fix_alt_m.push_back(p.alt_hae_m);
      const double slope_mps = analysis::least_squares_slope(fix_t_s, fix_alt_m);
      const double vd_heights = std::isfinite(slope_mps) ? -slope_mps : 0;
      const auto truth = analysis::flight_path_from_velocity(vn, ve, vd);
      for (const auto& p : site.track) {
        const auto path = analysis::flight_path_from_velocity(
            p.vn_mps, p.ve_mps, std::isfinite(p.vd_mps) ? p.vd_mps : vd_heights);
        keep_worst(path_pitch_worst_deg, path.pitch_deg - truth.pitch_deg);
        keep_worst(heading_worst_deg, analysis::wrap_deg(path.heading_deg - truth.heading_deg));
      }
      path_json = {{"truth_pitch_deg", truth.pitch_deg},
                   {"truth_heading_deg", truth.heading_deg},
                   {"vd_from_heights_mps", vd_heights},
                   {"fixes", site.track.size()},
                   {"path_pitch_error_deg", path_pitch_worst_deg},
                   {"heading_error_deg", heading_worst_deg}};
    }
  }
  // ---- measurements and verdict
  const double duration_s = t_last_s - t_first_s;
  const auto& counts = in.counts;
  // Each measurement's unit from the registry (measurements.hpp): one name, one unit everywhere.
  auto m = [](const char* name, double value) {
    const MeasurementInfo* info = find_measurement(name);
    if (!info) throw std::logic_error(std::string("measurement '") + name + "' is not registered");
    return Measurement{name, value, std::string(info->unit)};
  };
  // Samples lost: the places on the device's sample grid (mag.csv's t_s, fitted to the receipt
  // times at the unit's rate) between its first and last sample that no sample filled. The same
  // rule in simulated and hardware runs; a frame torn or failing its checks leaves a place empty.
  const double grid_hz = in.rate_hz > 0 ? in.rate_hz : profile.mag.rate_hz;
  const double lost =
      std::max(0.0, std::round((t_last_s - t_first_s) * grid_hz) + 1 - static_cast<double>(n));
  std::vector<Measurement> ms = {
      m("mag_mae_raw_pct", mae_raw_sum / 3),
      m("mag_mae_filtered_pct", mae_f_sum / 3),
      m("filter_improvement", mae_f_sum > 0 ? mae_raw_sum / mae_f_sum : 0),
      m("field_norm_mae_filtered_pct", ef_norm_stats.mae_pct),
      m("roll_rms_raw_deg", er_roll_stats.rms),
      m("roll_rms_filtered_deg", ef_roll_stats.rms),
      m("cal_residual_rms_pct", best.residual_rms_pct),
      m("cal_sphere_coverage", cal_truth.quality.empty() ? 0 : cal_truth.quality[0].value),
      m("hard_iron_gauss", best.offset.norm()),
      m("misalignment_max_deg",
        best.misalignment_deg ? best.misalignment_deg->cwiseAbs().maxCoeff() : 0),
      m("mag_rate_hz", static_cast<double>(n - 1) / duration_s),
      m("mag_dropped_bytes", counts.at("mag_dropped_bytes").get<double>()),
      m("mag_samples", static_cast<double>(n)),
      m("mag_samples_lost", lost),
      m("filter_rejected", static_cast<double>(rejected)),
      m("filter_nis_mean", nis_sum / 3),
      m("filter_nees_mean", nees_sum / 3),
      m("gnss_fixes", static_cast<double>(site.fixes)),
      m("mag_latency_ms", delay_s * 1000),
      m("mag_rx_jitter_ms", mag.rx_jitter_ms),
  };
  if (!spins.empty()) {
    ms.push_back(m("spin_rate_error_pct", spin_worst_pct));
    ms.push_back(m("spin_roll_rms_deg", spin_roll_f_stats.rms));
  }
  const auto heading_raw_stats = heading_raw_acc.stats(),
             heading_cal_stats = heading_cal_acc.stats();
  if (heading_cal_stats.n > 0) {
    ms.push_back(m("heading_error_raw_deg", heading_raw_stats.rms));
    ms.push_back(m("heading_error_cal_deg", heading_cal_stats.rms));
    ms.push_back(m("heading_error_raw_max_deg", heading_raw_stats.max_abs));
    ms.push_back(m("heading_error_cal_max_deg", heading_cal_stats.max_abs));
  }
  if (!path_json.is_null()) {
    ms.push_back(m("path_pitch_error_deg", path_pitch_worst_deg));
    ms.push_back(m("heading_error_deg", heading_worst_deg));
  }
  if (verify) {
    ms.push_back(m("verify_residual_rms_pct", verify->first));
    ms.push_back(m("verify_norm_error_rms_pct", verify->second));
  }
  const Judgement judged =
      judge(ms, profile, best, manifest.value("mode", "simulated") != "hardware");
  nlohmann::json res;
  res["verdict"] = core::name(judged.verdict);
  res["reason"] = judged.reason;
  for (const char* k :
       {"schema_version", "unit", "station", "operator", "code_version", "seed", "profile", "mode"})
    if (manifest.contains(k)) res[k] = manifest[k];
  res["measurements"] = judged.measurements;
  if (!judged.unmatched.empty()) res["unmatched_limits"] = judged.unmatched;
  if (!judged.not_applied.empty()) res["limits_not_applied"] = judged.not_applied;
  res["reference_field"] = {
      {"model", wmm.model_name()}, {"lat_deg", site.lat},  {"lon_deg", site.lon},
      {"alt_hae_m", site.alt_hae}, {"date", site.date},    {"north_nT", f.north_nT},
      {"east_nT", f.east_nT},      {"down_nT", f.down_nT}, {"total_nT", f.total_nT()}};
  res["calibration"] = {{"best", best.method}, {"methods", methods}, {"gates", judged.gates}};
  res["filter"] = {
      {"model", "current"},
      {"axes", axes_json},
      {"field_norm", {{"raw", stats_json(er_norm_stats)}, {"filtered", stats_json(ef_norm_stats)}}},
      {"roll_deg", {{"raw", stats_json(er_roll_stats)}, {"filtered", stats_json(ef_roll_stats)}}},
      {"latency_s", delay_s}};
  if (heading_cal_stats.n > 0)
    res["heading_deg"] = {{"held_samples", heading_cal_stats.n},
                          {"raw", stats_json(heading_raw_stats)},
                          {"calibrated", stats_json(heading_cal_stats)}};
  if (!spins.empty())
    res["spin"] = {
        {"steps", spins},
        {"roll_deg",
         {{"raw", stats_json(spin_roll_raw_stats)}, {"filtered", stats_json(spin_roll_f_stats)}}}};
  if (!path_json.is_null()) res["gnss_path"] = path_json;
  write_json(dir / "results.json", res);
  return res;
}

}  // namespace hilbench::bench
