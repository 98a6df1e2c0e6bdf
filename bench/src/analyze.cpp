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
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/verdict.hpp"
#include "hilbench/core/csv.hpp"
#include "hilbench/core/paths.hpp"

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
// reached (an aborted run) has none.
std::vector<SpinWindow> spin_windows(const Profile& p, const std::vector<double>& t_s,
                                     const std::vector<double>& rate_dps) {
  std::vector<SpinWindow> out;
  size_t from = 0;
  for (const Step& s : p.steps) {
    if (s.kind != Step::Kind::kRate || s.axis != 0 || s.rate_dps == 0) continue;
    const double tol_dps = std::max(0.01 * std::abs(s.rate_dps), 0.5);
    auto at_rate = [&](size_t i) { return std::abs(rate_dps[i] - s.rate_dps) <= tol_dps; };
    for (size_t i = from; i < t_s.size();) {
      if (!at_rate(i)) {
        ++i;
        continue;
      }
      size_t j = i;
      double sum = 0;
      while (j < t_s.size() && at_rate(j)) sum += rate_dps[j++];
      if (t_s[j - 1] - t_s[i] >= 1.0) {
        out.push_back({s.line, s.rate_dps, t_s[i], t_s[j - 1], sum / static_cast<double>(j - i)});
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
  UnitInput in{core::read_csv((dir / "mag.csv").string()),
               core::read_csv((dir / "table.csv").string()),
               read_gnss_site((dir / "gnss.csv").string()), manifest.at("counts")};
  return analyze_unit(std::move(in), profile, manifest, run_dir);
}

nlohmann::json analyze_unit(UnitInput in, const Profile& profile, const nlohmann::json& manifest,
                            const std::string& out_dir) {
  const fs::path dir(out_dir);
  const core::Table& mag = in.mag;
  const core::Table& tab = in.table;
  if (mag.rows.size() < 100)
    throw std::runtime_error("mag.csv: only " + std::to_string(mag.rows.size()) + " samples");
  if (tab.rows.size() < 10)
    throw std::runtime_error("table.csv: only " + std::to_string(tab.rows.size()) + " table polls");
  const GnssSite& site = in.site;
  if (!site.fixes)
    throw std::runtime_error("gnss.csv: no valid GNSS fix: the reference field needs the site");
  const analysis::ReferenceField wmm(core::magnetic_dir());
  const auto f = wmm.at(site.lat, site.lon, site.alt_hae, analysis::fractional_year(site.date));
  const Vector3d h_n = Vector3d(f.north_nT, f.east_nT, f.down_nT) * 1e-5;  // gauss

  const auto t = mag.values("t_s");
  const size_t n = t.size();
  std::vector<Vector3d> m_all;
  m_all.reserve(n);
  {
    const size_t jx = mag.column("x_gauss"), jy = mag.column("y_gauss"), jz = mag.column("z_gauss");
    for (const auto r : mag.rows) m_all.emplace_back(r[jx], r[jy], r[jz]);
  }
  // Receipt-time jitter: the spread of each sample's receipt against its place on the device's
  // sample grid (a host that slipped, a USB adapter that batches).
  double rx_jitter_ms = 0;
  if (mag.has("t_rx_s")) {
    const size_t j_rx = mag.column("t_rx_s");
    double sum = 0, sum2 = 0;
    for (size_t i = 0; i < n; ++i) {
      const double d = (mag.rows[i][j_rx] - t[i]) * 1000;
      sum += d, sum2 += d * d;
    }
    const double count = static_cast<double>(n);
    rx_jitter_ms = std::sqrt(std::max(0.0, sum2 / count - (sum / count) * (sum / count)));
  }
  in.mag = core::Table{};  // what the analysis needs of it is in t, m_all and rx_jitter_ms
  const auto tt = tab.values("t_s");
  std::array<std::vector<double>, 3> ang_tab = {tab.values("roll_deg"), tab.values("pitch_deg"),
                                                tab.values("yaw_deg")};
  std::array<std::vector<double>, 3> rate_tab = {
      tab.values("roll_rate_dps"), tab.values("pitch_rate_dps"), tab.values("yaw_rate_dps")};

  // Truth at the samples, shifted by the sensor's latency against the table (estimated below): the
  // angles, and the reference field in the body frame (h_body = R_nb^T h_n: a third of the
  // rotations' memory, which long runs feel).
  auto truth_at = [&](double delay_s, std::vector<Vector3d>& h_body, std::vector<char>& ok,
                      std::array<std::vector<double>, 3>& ang) {
    std::vector<double> ts(n);
    for (size_t i = 0; i < n; ++i) ts[i] = t[i] - delay_s;
    for (int a = 0; a < 3; ++a)
      ang[a] = analysis::interpolate_hermite(tt, ang_tab[a], rate_tab[a], ts);
    h_body.assign(n, Vector3d::Zero());
    ok.assign(n, 0);
    for (size_t i = 0; i < n; ++i) {
      ok[i] = std::isfinite(ang[0][i]) && std::isfinite(ang[1][i]) && std::isfinite(ang[2][i]);
      if (ok[i])
        h_body[i] = analysis::rotation_nb(ang[0][i], ang[1][i], ang[2][i]).transpose() * h_n;
    }
  };

  std::vector<Vector3d> h_body;
  std::vector<char> ok;
  std::array<std::vector<double>, 3> ang;
  truth_at(0.0, h_body, ok, ang);

  analysis::QualityLimits ql;
  ql.expected_field = h_n.norm();
  auto fit_truth_now = [&] {
    std::vector<Vector3d> m, hb;
    m.reserve(n), hb.reserve(n);
    for (size_t i = 0; i < n; ++i)
      if (ok[i]) m.push_back(m_all[i]), hb.push_back(h_body[i]);
    return std::make_pair(analysis::fit_truth_body(m, hb), m);
  };
  // Latency of the magnetometer against the table: a first truth fit, then the delay that best
  // aligns the calibrated x axis with the expected one; refit at that delay.
  auto [cal0, m0] = fit_truth_now();
  double delay_s = 0;
  {
    const double dt = 1.0 / (in.rate_hz > 0 ? in.rate_hz : profile.mag.rate_hz);
    std::vector<double> meas, expv;
    for (size_t i = 0; i < n; ++i) {
      if (!ok[i]) continue;
      const Vector3d c = cal0.apply(m_all[i]);
      const Vector3d& e = h_body[i];
      meas.push_back(c.x() + c.y() + c.z());
      expv.push_back(e.x() + e.y() + e.z());
    }
    delay_s = analysis::estimate_delay_s(meas, expv, dt, 0.25);
    truth_at(delay_s, h_body, ok, ang);
  }
  std::vector<Vector3d>().swap(m0);
  auto [cal_truth, m_used] = fit_truth_now();
  analysis::evaluate_quality(cal_truth, m_used, ql);
  std::vector<Vector3d>().swap(m_used);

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
    std::vector<double> rv, rn;
    for (size_t i = 0; i < n; ++i) {
      if (!ok[i]) continue;
      const Vector3d c = vc.apply(m_all[i]);
      const Vector3d& e = h_body[i];
      rv.push_back((c - e).norm());
      rn.push_back(c.norm() - h_n.norm());
    }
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
    for (size_t i = 0; i < rv.size(); ++i)
      if (rv[i] <= cut) ss_vec += rv[i] * rv[i], ss_norm += rn[i] * rn[i], ++nv;
    const double d = static_cast<double>(std::max<size_t>(nv, 1));
    verify = std::make_pair(100 * std::sqrt(ss_vec / d) / h_n.norm(),
                            100 * std::sqrt(ss_norm / d) / h_n.norm());
  }
  nlohmann::json cal_json = analysis::to_json(best);
  cal_json["reference_field_gauss"] = {h_n.x(), h_n.y(), h_n.z()};
  {
    std::ofstream o(dir / "calibration.json");
    o << cal_json.dump(2) << '\n';
  }

  // ---- filter each calibrated axis; compare with the expected body field from truth
  std::vector<double> ts;
  std::array<std::vector<double>, 3> raw_c, expect;
  std::vector<double> roll_truth, pitch_truth, yaw_truth;
  {
    const size_t n_ok = static_cast<size_t>(std::count(ok.begin(), ok.end(), 1));
    for (auto* v : {&ts, &raw_c[0], &raw_c[1], &raw_c[2], &expect[0], &expect[1], &expect[2],
                    &roll_truth, &pitch_truth, &yaw_truth})
      v->reserve(n_ok);
  }
  for (size_t i = 0; i < n; ++i) {
    if (!ok[i]) continue;
    const Vector3d c = best.apply(m_all[i]);
    const Vector3d& e = h_body[i];
    ts.push_back(t[i]);
    for (int k = 0; k < 3; ++k) raw_c[k].push_back(c(k)), expect[k].push_back(e(k));
    roll_truth.push_back(ang[0][i]);
    pitch_truth.push_back(ang[1][i]);
    yaw_truth.push_back(ang[2][i]);
  }
  // The per-sample arrays of the fits are done with: a long run feels each of them.
  std::vector<Vector3d>().swap(m_all);
  std::vector<Vector3d>().swap(h_body);
  for (auto& a : ang) std::vector<double>().swap(a);
  analysis::FilterParams fp;
  fp.model = analysis::Model::kCurrent;
  std::array<analysis::FilterResult, 3> filt;
  nlohmann::json axes_json = nlohmann::json::object();
  double mae_raw_sum = 0, mae_f_sum = 0, nis_sum = 0, nees_sum = 0;
  size_t rejected = 0;
  const char* an[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    filt[k] = analysis::run_filter(ts, raw_c[k], fp);
    const auto er = analysis::error_stats(raw_c[k], expect[k]);
    const auto ef = analysis::error_stats(filt[k].x, expect[k]);
    mae_raw_sum += er.mae_pct;
    mae_f_sum += ef.mae_pct;
    rejected += filt[k].n_rejected;
    // NEES of the filtered value against the expected field (truth known on the bench): ~1 when the
    // filter's variance is honest; NIS the same for the innovations.
    double nees = 0;
    for (size_t i = 0; i < ts.size(); ++i)
      nees += std::pow(filt[k].x[i] - expect[k][i], 2) / filt[k].var[i];
    nees /= static_cast<double>(ts.size());
    std::vector<double>().swap(filt[k].var);  // nothing else reads it
    nis_sum += filt[k].mean_nis;
    nees_sum += nees;
    axes_json[an[k]] = {{"raw", stats_json(er)},
                        {"filtered", stats_json(ef)},
                        {"sigma", filt[k].used.sigma},
                        {"a_max", filt[k].used.a_max},
                        {"alpha_hz", filt[k].used.alpha_hz},
                        {"rejected", filt[k].n_rejected},
                        {"mean_nis", filt[k].mean_nis},
                        {"mean_nees", nees}};
  }
  std::vector<double> norm_raw, norm_f, norm_e, roll_raw, roll_f;
  for (auto* v : {&norm_raw, &norm_f, &norm_e, &roll_raw, &roll_f}) v->reserve(ts.size());
  for (size_t i = 0; i < ts.size(); ++i) {
    const Vector3d r(raw_c[0][i], raw_c[1][i], raw_c[2][i]);
    const Vector3d fv(filt[0].x[i], filt[1].x[i], filt[2].x[i]);
    norm_raw.push_back(r.norm());
    norm_f.push_back(fv.norm());
    norm_e.push_back(h_n.norm());
    roll_raw.push_back(analysis::roll_from_field(r, h_n, pitch_truth[i], yaw_truth[i]));
    roll_f.push_back(analysis::roll_from_field(fv, h_n, pitch_truth[i], yaw_truth[i]));
  }
  auto roll_err = [&](const std::vector<double>& est) {
    std::vector<double> e, z(est.size(), 0.0);
    for (size_t i = 0; i < est.size(); ++i) e.push_back(analysis::wrap_deg(est[i] - roll_truth[i]));
    return analysis::error_stats(e, z);
  };
  const auto er_roll = roll_err(roll_raw), ef_roll = roll_err(roll_f);

  // ---- eqs 4-6 (spin rate) and eq 3 (roll) while the roll axis spins: the projectile case
  nlohmann::json spins = nlohmann::json::array();
  double spin_worst_pct = std::nan("");
  std::vector<double> spin_roll_raw, spin_roll_f, spin_zero;
  for (const SpinWindow& w : spin_windows(profile, tt, rate_tab[0])) {
    std::vector<double> st, sy, sz;
    for (size_t i = 0; i < ts.size(); ++i) {
      const double t_table_s = ts[i] - delay_s;  // on the table's time, as the truth is
      if (t_table_s < w.t0_s || t_table_s > w.t1_s) continue;
      st.push_back(ts[i]), sy.push_back(raw_c[1][i]), sz.push_back(raw_c[2][i]);
      spin_roll_raw.push_back(analysis::wrap_deg(roll_raw[i] - roll_truth[i]));
      spin_roll_f.push_back(analysis::wrap_deg(roll_f[i] - roll_truth[i]));
    }
    if (st.size() < 10) continue;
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
  spin_zero.assign(spin_roll_f.size(), 0.0);
  const auto spin_roll_raw_stats = analysis::error_stats(spin_roll_raw, spin_zero);
  const auto spin_roll_f_stats = analysis::error_stats(spin_roll_f, spin_zero);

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
  const auto er_norm = analysis::error_stats(norm_raw, norm_e),
             ef_norm = analysis::error_stats(norm_f, norm_e);

  {  // filtered.csv: the filter's input and output per sample, a row at a time
    const int g = kGaussDecimals, d = kDegDecimals;
    core::CsvWriter out((dir / "filtered.csv").string(),
                        {"t_s", "x_cal", "y_cal", "z_cal", "x_filtered", "y_filtered", "z_filtered",
                         "x_expected", "y_expected", "z_expected", "x_rejected", "y_rejected",
                         "z_rejected", "roll_truth_deg", "roll_raw_deg", "roll_filtered_deg"},
                        {kTimeDecimals, g, g, g, g, g, g, g, g, g, 0, 0, 0, d, d, d});
    for (size_t i = 0; i < ts.size(); ++i)
      out.row({ts[i], raw_c[0][i], raw_c[1][i], raw_c[2][i], filt[0].x[i], filt[1].x[i],
               filt[2].x[i], expect[0][i], expect[1][i], expect[2][i], double(filt[0].rejected[i]),
               double(filt[1].rejected[i]), double(filt[2].rejected[i]), roll_truth[i], roll_raw[i],
               roll_f[i]});
    out.close();
  }

  // ---- measurements and verdict
  const double duration_s = t.back() - t.front();
  const auto& counts = in.counts;
  std::vector<Measurement> ms = {
      {"mag_mae_raw_pct", mae_raw_sum / 3, "%"},
      {"mag_mae_filtered_pct", mae_f_sum / 3, "%"},
      {"filter_improvement", (mae_f_sum > 0 ? mae_raw_sum / mae_f_sum : 0), "x"},
      {"field_norm_mae_filtered_pct", ef_norm.mae_pct, "%"},
      {"roll_rms_raw_deg", er_roll.rms, "deg"},
      {"roll_rms_filtered_deg", ef_roll.rms, "deg"},
      {"cal_residual_rms_pct", best.residual_rms_pct, "%"},
      {"cal_sphere_coverage", cal_truth.quality.empty() ? 0 : cal_truth.quality[0].value,
       "fraction"},
      {"hard_iron_gauss", best.offset.norm(), "gauss"},
      {"misalignment_max_deg",
       best.misalignment_deg ? best.misalignment_deg->cwiseAbs().maxCoeff() : 0, "deg"},
      {"mag_rate_hz", static_cast<double>(n - 1) / duration_s, "Hz"},
      {"mag_dropped_bytes", counts.at("mag_dropped_bytes").get<double>(), "bytes"},
      {"mag_samples", static_cast<double>(n), "samples"},
      {"filter_rejected", static_cast<double>(rejected), "samples"},
      {"filter_nis_mean", nis_sum / 3, ""},
      {"filter_nees_mean", nees_sum / 3, ""},
      {"gnss_fixes", static_cast<double>(site.fixes), "fixes"},
      {"mag_latency_ms", delay_s * 1000, "ms"},
      {"mag_rx_jitter_ms", rx_jitter_ms, "ms"},
  };
  if (!spins.empty()) {
    ms.push_back({"spin_rate_error_pct", spin_worst_pct, "%"});
    ms.push_back({"spin_roll_rms_deg", spin_roll_f_stats.rms, "deg"});
  }
  if (!path_json.is_null()) {
    ms.push_back({"path_pitch_error_deg", path_pitch_worst_deg, "deg"});
    ms.push_back({"heading_error_deg", heading_worst_deg, "deg"});
  }
  if (verify) {
    ms.push_back({"verify_residual_rms_pct", verify->first, "%"});
    ms.push_back({"verify_norm_error_rms_pct", verify->second, "%"});
  }
  if (counts.contains("mag_samples_sent"))
    ms.push_back({"mag_samples_lost",
                  counts.at("mag_samples_sent").get<double>() - static_cast<double>(n), "samples"});
  const Judgement judged = judge(ms, profile, best);
  nlohmann::json res;
  res["verdict"] = judged.verdict;
  res["reason"] = judged.reason;
  for (const char* k :
       {"schema_version", "unit", "station", "operator", "code_version", "seed", "profile", "mode"})
    if (manifest.contains(k)) res[k] = manifest[k];
  res["measurements"] = judged.measurements;
  res["reference_field"] = {
      {"model", wmm.model_name()}, {"lat_deg", site.lat},  {"lon_deg", site.lon},
      {"alt_hae_m", site.alt_hae}, {"date", site.date},    {"north_nT", f.north_nT},
      {"east_nT", f.east_nT},      {"down_nT", f.down_nT}, {"total_nT", f.total_nT()}};
  res["calibration"] = {{"best", best.method}, {"methods", methods}, {"gates", judged.gates}};
  res["filter"] = {
      {"model", "current"},
      {"axes", axes_json},
      {"field_norm", {{"raw", stats_json(er_norm)}, {"filtered", stats_json(ef_norm)}}},
      {"roll_deg", {{"raw", stats_json(er_roll)}, {"filtered", stats_json(ef_roll)}}},
      {"latency_s", delay_s}};
  if (!spins.empty())
    res["spin"] = {
        {"steps", spins},
        {"roll_deg",
         {{"raw", stats_json(spin_roll_raw_stats)}, {"filtered", stats_json(spin_roll_f_stats)}}}};
  if (!path_json.is_null()) res["gnss_path"] = path_json;
  {
    std::ofstream o(dir / "results.json");
    o << res.dump(2) << '\n';
  }
  return res;
}

}  // namespace hilbench::bench
