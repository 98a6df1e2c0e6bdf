#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "hilbench/analysis/attitude.hpp"
#include "hilbench/analysis/calibration.hpp"
#include "hilbench/analysis/field.hpp"
#include "hilbench/analysis/filter.hpp"
#include "hilbench/analysis/metrics.hpp"
#include "hilbench/analysis/timing.hpp"

using namespace hilbench::analysis;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {
// Li et al. 2023, section 4.2: published coefficients (divided by 2565.811247).
// docs/paper-notes.md: they follow right-hand side -1.
std::array<double, 9> paper_coefficients() {
  const double d = 2565.811247;
  return {1 / d,          1.837615 / d,  1.877370 / d,  0, 0, 0,
          101.157957 / d, 47.310269 / d, -93.622268 / d};
}
}  // namespace

TEST(PaperCalibration, DerivesPublishedCentreAndRadiiFromPublishedCoefficients) {
  const auto g = geometry_from_coefficients(paper_coefficients(), -1.0);
  EXPECT_NEAR(g.centre.x(), -50.5790, 5e-5);
  EXPECT_NEAR(g.centre.y(), -12.8727, 5e-5);
  EXPECT_NEAR(g.centre.z(), 24.9344, 5e-5);
  EXPECT_NEAR(g.radii.x(), 38.2640, 5e-5);
  EXPECT_NEAR(g.radii.y(), 28.2269, 5e-5);
  EXPECT_NEAR(g.radii.z(), 27.9265, 5e-5);
}

TEST(PaperCalibration, FitRecoversEllipsoidWhoseInteriorExcludesTheOrigin) {
  const Vector3d c(-50.5790, -12.8727, 24.9344), r(38.2640, 28.2269, 27.9265);
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0, 1);
  std::vector<Vector3d> m;
  for (int i = 0; i < 4250; ++i) {
    Vector3d u(n(rng), n(rng), n(rng));
    u.normalize();
    m.push_back(c + r.cwiseProduct(u));
  }
  const Calibration cal = fit_paper(m);
  EXPECT_NEAR((cal.offset - c).norm(), 0, 1e-6);
  EXPECT_NEAR((cal.radii - r).norm(), 0, 1e-6);
  // Eq 14/15: scaled onto the Y radius.
  EXPECT_NEAR(cal.field_magnitude, r.y(), 1e-6);
  EXPECT_NEAR(cal.matrix(0, 0), r.y() / r.x(), 1e-6);
  EXPECT_LT(cal.residual_rms_pct, 1e-6);
}

TEST(EllipsoidCalibration, RobustToFullSoftIronLargeHardIronNoiseAndJumps) {
  // Issue 6's target case: cross-axis soft iron, hard iron larger than the field, 0.5 % noise,
  // 1 % of samples thrown off by 25 % of the field.
  const double B = 0.5;
  Matrix3d S;
  S << 1.10, 0.06, -0.04, 0.06, 0.92, 0.05, -0.04, 0.05, 1.03;
  const Vector3d hard(0.7, -0.4, 0.3);
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  std::vector<Vector3d> m;
  for (int i = 0; i < 5000; ++i) {
    Vector3d u(n(rng), n(rng), n(rng));
    u.normalize();
    Vector3d v = S * (B * u) + hard + 0.005 * B * Vector3d(n(rng), n(rng), n(rng));
    if (u01(rng) < 0.01) v += 0.25 * B * Vector3d(n(rng), n(rng), n(rng)).normalized();
    m.push_back(v);
  }
  const Calibration cal = fit_ellipsoid(m, B);
  EXPECT_LT((cal.offset - hard).norm(), 0.005 * B);
  EXPECT_LT(cal.n_used, m.size());  // the jumps were trimmed
  // On the noisy samples themselves the spread cannot go below the 0.5 % noise: it reaches that
  // floor. (The 0.3 % target on the true field: MeetsIssueSixTargetOnTheTrueField.)
  EXPECT_LT(cal.residual_rms_pct, 0.6);
}

// The geometric refinement (Levenberg-Marquardt on the radial residual, its Jacobian in closed
// form) ends at a minimum of the radial residual: with 5 % noise on a partly covered sphere the
// algebraic fit alone is biased, and moving the offset away from the result along any axis makes
// the residual no smaller.
TEST(EllipsoidCalibration, EndsAtAMinimumOfTheRadialResidual) {
  const double B = 0.5;
  const Vector3d hard(0.3, -0.2, 0.1);
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0, 1);
  std::vector<Vector3d> m;
  while (m.size() < 5000) {
    Vector3d u(n(rng), n(rng), n(rng));
    u.normalize();
    if (u.z() < -0.3) continue;  // part of the sphere only
    m.push_back(Vector3d(1.2, 0.9, 1.0).cwiseProduct(B * u) + hard +
                0.05 * B * Vector3d(n(rng), n(rng), n(rng)));
  }
  const Calibration cal = fit_ellipsoid(m, B);
  auto rms = [&](const Vector3d& offset) {
    double ss = 0;
    for (const auto& v : m) ss += std::pow((cal.matrix * (v - offset)).norm() - B, 2);
    return std::sqrt(ss / static_cast<double>(m.size()));
  };
  const double at = rms(cal.offset);
  for (int axis = 0; axis < 3; ++axis)
    for (const double step : {-2e-3 * B, 2e-3 * B}) {
      Vector3d moved = cal.offset;
      moved(axis) += step;
      EXPECT_GE(rms(moved), at * (1 - 1e-5)) << "axis " << axis << " step " << step;
    }
}

TEST(EllipsoidCalibration, RefusesSamplesInAPlane) {
  std::vector<Vector3d> m;
  for (int i = 0; i < 100; ++i) m.emplace_back(std::cos(i * 0.1), std::sin(i * 0.1), 0.0);
  EXPECT_THROW(fit_ellipsoid(m), CalibrationError);
  EXPECT_THROW(fit_paper(m), CalibrationError);
}

TEST(TruthCalibration, RecoversSoftIronHardIronAndMisalignment) {
  const Vector3d h_n(0.28, -0.07, 0.47);
  const Matrix3d mis = rotation_nb(0.8, -0.5, 1.2);
  Matrix3d S;
  S << 1.05, 0.03, -0.02, 0.03, 0.97, 0.01, -0.02, 0.01, 1.02;
  const Vector3d b(0.12, -0.08, 0.05);
  std::vector<Vector3d> m;
  std::vector<Matrix3d> R;
  for (int i = 0; i < 300; ++i) {
    const Matrix3d Ri = rotation_nb(i * 37.0, std::fmod(i * 23.0, 160.0) - 80, i * 71.0);
    R.push_back(Ri);
    m.push_back(S * (mis.transpose() * (Ri.transpose() * h_n)) + b);
  }
  const Calibration cal = fit_truth(m, R, h_n);
  EXPECT_LT((cal.offset - b).norm(), 1e-9);
  ASSERT_TRUE(cal.misalignment_deg.has_value());
  EXPECT_NEAR(cal.misalignment_deg->x(), 0.8, 0.05);
  EXPECT_NEAR(cal.misalignment_deg->y(), -0.5, 0.05);
  EXPECT_NEAR(cal.misalignment_deg->z(), 1.2, 0.05);
  for (size_t i = 0; i < m.size(); ++i)
    EXPECT_LT((cal.apply(m[i]) - R[i].transpose() * h_n).norm(), 1e-9);
  // The same fit from the body-frame field the run's analysis keeps instead of the rotations.
  std::vector<Eigen::Vector3d> h_body;
  for (const auto& Ri : R) h_body.push_back(Ri.transpose() * h_n);
  const Calibration body = fit_truth_body(m, h_body);
  EXPECT_LT((body.offset - cal.offset).norm(), 1e-12);
  EXPECT_LT((body.matrix - cal.matrix).norm(), 1e-12);
  EXPECT_NEAR(body.residual_rms_pct, cal.residual_rms_pct, 1e-12);
  h_body.pop_back();
  EXPECT_THROW(fit_truth_body(m, h_body), CalibrationError);
}

// The truth fit keeps the samples within its robust band and reports their residual from the
// last QR (not from a pass of its own). With Gaussian noise cut at 3 sigma every clean sample is
// in the band (for such residual norms it spans [-0.8, 3.8] sigma) and every jump far outside
// it, so the kept set is known and the residual can be summed here. Both
// paths: 20k samples (trimming on all of them) and 300k (trimming settled on a subsample, then
// one judging and fitting pass over all).
TEST(TruthCalibration, KeepsTheCleanSamplesAndReportsTheirResidual) {
  const Vector3d h_n(0.28, -0.07, 0.47);
  Matrix3d S;
  S << 1.05, 0.03, -0.02, 0.03, 0.97, 0.01, -0.02, 0.01, 1.02;
  const Vector3d b(0.12, -0.08, 0.05);
  for (const size_t n : {20000u, 300000u}) {
    std::mt19937 rng(3);
    std::normal_distribution<double> noise(0, 1e-3);
    std::uniform_real_distribution<double> angle(-180, 180);
    std::vector<Vector3d> m, h_body;
    std::vector<char> clean;
    for (size_t i = 0; i < n; ++i) {
      const Vector3d hb = rotation_nb(angle(rng), angle(rng) / 2.2, angle(rng)).transpose() * h_n;
      Vector3d e;
      do e = Vector3d(noise(rng), noise(rng), noise(rng));
      while (e.norm() > 3e-3);
      Vector3d v = S * hb + b + e;
      clean.push_back(i % 97 != 5);
      if (!clean.back()) v += Vector3d(0.2, -0.15, 0.1);  // a jump: ~50 % of the field
      m.push_back(v), h_body.push_back(hb);
    }
    const Calibration c = fit_truth_body(m, h_body);
    const auto n_clean = static_cast<size_t>(std::count(clean.begin(), clean.end(), 1));
    EXPECT_EQ(c.n_used, n_clean) << n;
    double ss = 0;
    for (size_t i = 0; i < n; ++i)
      if (clean[i]) ss += (c.apply(m[i]) - h_body[i]).squaredNorm();
    const double rms_pct = 100 * std::sqrt(ss / static_cast<double>(n_clean)) / h_n.norm();
    EXPECT_NEAR(c.residual_rms_pct, rms_pct, 1e-9 * rms_pct) << n;
    EXPECT_LT((c.offset - b).norm(), 1e-4) << n;
  }
}

TEST(ReferenceField, MatchesNoaaWmm2025TestValues) {
  // fixtures/wmm/WMM2025_test_values.csv: NOAA's published WMM2025 test values (see its header).
  std::ifstream in(std::string(HILBENCH_FIXTURES_DIR) + "/wmm/WMM2025_test_values.csv");
  ASSERT_TRUE(in.good());
  const ReferenceField wmm(std::string(HILBENCH_MAGNETIC_DIR));
  std::string line;
  int rows = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line[0] == 'y') continue;
    std::stringstream ss(line);
    double year, h_km, lat, lon, x, y, z, decl;
    char c;
    ss >> year >> c >> h_km >> c >> lat >> c >> lon >> c >> x >> c >> y >> c >> z >> c >> decl;
    const auto f = wmm.at(lat, lon, h_km * 1000, year);
    // NOAA prints 0.1 nT; the model agrees to well under 1 nT.
    EXPECT_NEAR(f.north_nT, x, 0.5) << line;
    EXPECT_NEAR(f.east_nT, y, 0.5) << line;
    EXPECT_NEAR(f.down_nT, z, 0.5) << line;
    EXPECT_NEAR(f.declination_deg(), decl, 0.01) << line;
    ++rows;
  }
  EXPECT_EQ(rows, 12);
}

TEST(Attitude, Eq3RecoversRollFromBodyField) {
  const Vector3d h_n(0.28, -0.07, 0.47);
  for (double roll : {-170.0, -60.0, 0.0, 33.0, 179.0})
    for (double pitch : {-40.0, 0.0, 25.0})
      for (double yaw : {-120.0, 10.0, 95.0}) {
        const Vector3d h_b = rotation_nb(roll, pitch, yaw).transpose() * h_n;
        EXPECT_NEAR(wrap_deg(roll_from_field(h_b, h_n, pitch, yaw) - roll), 0, 1e-9);
      }
}

TEST(Filter, SingerSeriesAndClosedFormAgreeAtTheSwitchPoint) {
  // alpha*T = 0.5 is where the exact closed forms take over from the series/quadrature.
  const auto lo = singer_discrete(1.0, 0.5 - 1e-9), hi = singer_discrete(1.0, 0.5 + 1e-9);
  EXPECT_LT((lo.F - hi.F).norm(), 1e-8);
  EXPECT_LT((lo.Q - hi.Q).norm() / hi.Q.norm(), 1e-7);
  EXPECT_LT((lo.U - hi.U).norm(), 1e-8);
}

TEST(Filter, SmallAlphaTTendsToWhiteJerk) {
  const double T = 0.01;
  const auto d = singer_discrete(1e-6, T);
  EXPECT_NEAR(d.Q(0, 0), std::pow(T, 5) / 20, 1e-6 * std::pow(T, 5));
  EXPECT_NEAR(d.Q(2, 2), T, 1e-6 * T);
  EXPECT_NEAR(d.F(0, 2), T * T / 2, 1e-9);
}

TEST(Filter, CurrentModelCutsNoiseRejectsSpikesAndNeverDiverges) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  std::vector<double> t, z, truth;
  for (int i = 0; i < 3000; ++i) {
    const double ti = i * 0.01;
    const double x = std::sin(2 * M_PI * 0.3 * ti) + 0.5 * std::sin(2 * M_PI * 0.7 * ti);
    double zi = x + 0.03 * n(rng);
    if (u01(rng) < 0.01) zi += (u01(rng) < 0.5 ? -1 : 1) * 0.5;
    t.push_back(ti), z.push_back(zi), truth.push_back(x);
  }
  const auto f = run_filter(t, z, FilterParams{});
  const auto raw = error_stats(z, truth), fil = error_stats(f.x, truth);
  EXPECT_GT(f.n_rejected, 15u);
  EXPECT_LT(fil.mae, raw.mae / 2);
  for (double v : f.x) ASSERT_TRUE(std::isfinite(v));
  const auto s = run_smoother(t, z, FilterParams{});
  EXPECT_LT(error_stats(s.x, truth).mae, fil.mae);
}

// The filter has no preferred sign: the mirrored measurements (-z) give the mirrored estimate and
// the same rejections, for every model. A model that treats a negative acceleration apart from a
// positive one (the current model's adaptive variance without |x''|) breaks this, where error
// bounds on one signal do not notice.
TEST(Filter, AMirroredSignalGivesTheMirroredEstimateForEveryModel) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  std::vector<double> t, z, minus_z;
  for (int i = 0; i < 2000; ++i) {
    const double ti = i * 0.01;
    // Offset from zero, so that a mean acceleration of either sign is met along the way.
    const double x = 0.8 + std::sin(2 * M_PI * 0.4 * ti) + 0.3 * std::sin(2 * M_PI * 1.1 * ti);
    const double zi = x + 0.02 * n(rng) + (i % 311 == 7 ? 0.6 : 0.0);
    t.push_back(ti), z.push_back(zi), minus_z.push_back(-zi);
  }
  for (const Model m : {Model::kCurrent, Model::kSinger, Model::kCa, Model::kCv})
    for (const bool hold_mode : {true, false}) {
      if (hold_mode && m != Model::kCurrent) continue;  // the IMM is the current model's
      FilterParams p;
      p.model = m;
      p.hold_mode = hold_mode;
      const std::string what = std::string(model_name(m)) + (hold_mode ? " + hold IMM" : "");
      const auto a = run_filter(t, z, p), b = run_filter(t, minus_z, p);
      ASSERT_EQ(a.x.size(), b.x.size());
      double worst = 0;
      for (size_t i = 0; i < a.x.size(); ++i) worst = std::max(worst, std::abs(a.x[i] + b.x[i]));
      EXPECT_LT(worst, 1e-9) << what;
      EXPECT_EQ(a.rejected, b.rejected) << what;
      // And the smoother (the single current model, whatever hold_mode says).
      const auto sa = run_smoother(t, z, p), sb = run_smoother(t, minus_z, p);
      worst = 0;
      for (size_t i = 0; i < sa.x.size(); ++i) worst = std::max(worst, std::abs(sa.x[i] + sb.x[i]));
      EXPECT_LT(worst, 1e-9) << what << " smoother";
    }
}

TEST(Filter, RefusesTimestampsThatDoNotIncrease) {
  std::vector<double> t(20), z(20, 1.0);
  for (int i = 0; i < 20; ++i) t[i] = i * 0.01;
  t[7] = t[6];
  try {
    run_filter(t, z, FilterParams{});
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("row 8"), std::string::npos) << e.what();
  }
}

TEST(TimeBase, GridSampleTimesUndoReceiptJitterAndSurviveLostFrames) {
  // 100 Hz device; receipts late by 1..5 ms; frames 50..52 lost on the way, 2.5 s before the end.
  std::vector<double> rx, want;
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> late(0.001, 0.005);
  for (int k = 0; k < 300; ++k) {
    if (k >= 50 && k <= 52) continue;
    want.push_back(3.0 + k * 0.01);
    rx.push_back(want.back() + late(rng));
  }
  const auto t = grid_sample_times(rx, 100.0);
  ASSERT_EQ(t.size(), want.size());
  // What is left is the least delay in each segment: a constant offset, no jitter.
  const double off_a = t[0] - want[0], off_b = t[60] - want[60];
  EXPECT_GE(off_a, 0.001);
  EXPECT_LT(off_a, 0.002);
  EXPECT_GE(off_b, 0.001);
  EXPECT_LT(off_b, 0.002);
  for (size_t i = 0; i < t.size(); ++i)
    EXPECT_NEAR(t[i] - want[i], i < 50 ? off_a : off_b, 1e-9) << i;
}

TEST(TimeBase, OneLateDeliveryDoesNotShiftTheGrid) {
  std::vector<double> rx;
  for (int k = 0; k < 100; ++k) rx.push_back(1.0 + k * 0.01 + 0.002);
  rx[40] += 0.05;  // a scheduling hiccup: 5 periods late, then back to normal
  const auto t = grid_sample_times(rx, 100.0);
  for (int k = 0; k < 100; ++k) EXPECT_NEAR(t[k], 1.002 + k * 0.01, 1e-9) << k;
}

// A reader held up at the end of a run (a busy host) gets the last frames in one read, stamped
// back from it at the rate (hmr2300r::stamp_chunk): the whole tail is late by the same few ms and
// nothing after it shows the floor. Measured on the hardware path: a 7-frame read 4.44 ms late
// ended 1 of 7 samples of acceptance's mag.csv; CI's calibration run counted such a tail as 1
// lost sample (over half of a 154 Hz period) and FAILED. Late, not lost: the grid stays put.
TEST(TimeBase, ALateLastReadIsNotALostFrame) {
  const double rate_hz = 154, period_s = 1 / rate_hz;
  for (const double late_s : {0.0035, 0.0060}) {
    SCOPED_TRACE("tail " + std::to_string(late_s * 1000) + " ms late");
    std::vector<double> rx;
    for (int k = 0; k < 2000; ++k) rx.push_back(2.0 + k * period_s + 0.0001);
    const int tail = 7;
    const double read_s = 2.0 + 1999 * period_s + late_s;
    for (int i = 0; i < tail; ++i) rx[1999 - i] = read_s - i * period_s;
    const auto t = grid_sample_times(rx, rate_hz);
    for (int k = 0; k < 2000; ++k) EXPECT_NEAR(t[k], 2.0001 + k * period_s, 1e-9) << k;
  }
  // Frames lost with a second of samples after them still start a segment.
  std::vector<double> rx;
  for (int k = 0; k < 2000; ++k)
    if (k != 1800) rx.push_back(2.0 + k * period_s + 0.0001);
  const auto t = grid_sample_times(rx, rate_hz);
  EXPECT_NEAR(t.back() - t.front(), 1999 * period_s, 1e-9);
}

// The latency estimate goes through the series a block (65,536 samples) at a time, so that a long
// run's series need not be held: over four blocks it must give what the whole-series correlation
// gives, bit for bit (the reference below is the estimator as it was, on whole vectors), and find
// the delay put in.
static void latency_blocks_case(double delay_s) {
  SCOPED_TRACE("delay " + std::to_string(delay_s) + " s");
  const double dt = 1.0 / 154;
  const size_t n = 300000;
  std::mt19937 rng(8);
  std::normal_distribution<double> noise(0, 0.002);
  auto clean = [](double t) { return 0.3 * std::sin(2.1 * t) + 0.2 * std::sin(7.3 * t + 1); };
  std::vector<double> sig(n), ref(n);
  for (size_t i = 0; i < n; ++i) {
    const double t = static_cast<double>(i) * dt;
    ref[i] = clean(t);
    sig[i] = clean(t - delay_s) + noise(rng);
  }
  auto whole = [&](int L) {
    double ms = 0, mr = 0;
    for (size_t i = 0; i < n; ++i) ms += sig[i];
    for (size_t i = 0; i < n; ++i) mr += ref[i];
    ms /= static_cast<double>(n), mr /= static_cast<double>(n);
    auto corr = [&](int lag) {
      double c = 0;
      for (size_t i = 0; i < n; ++i) {
        const long j = static_cast<long>(i) - lag;
        if (j < 0 || j >= static_cast<long>(n)) continue;
        c += (sig[i] - ms) * (ref[j] - mr);
      }
      return c;
    };
    int best = 0;
    double best_c = -1e300;
    for (int lag = -L; lag <= L; ++lag)
      if (const double c = corr(lag); c > best_c) best_c = c, best = lag;
    const double cm = corr(best - 1), cp = corr(best + 1), den = cm - 2 * best_c + cp;
    return (best + (den < 0 ? 0.5 * (cm - cp) / den : 0)) * dt;
  };
  const double got = estimate_delay_s(sig, ref, dt, 0.25);
  EXPECT_EQ(got, whole(static_cast<int>(0.25 / dt)));
  EXPECT_NEAR(got, delay_s, 0.2 * dt);
  // Blocks filled on the fly (as the analysis does from the table's polls) give the same.
  const double on_the_fly = estimate_delay_s(
      n,
      [&](size_t i0, size_t i1, double* s, double* r) {
        for (size_t i = i0; i < i1; ++i) s[i - i0] = sig[i], r[i - i0] = ref[i];
      },
      dt, 0.25);
  EXPECT_EQ(on_the_fly, got);
}

TEST(Latency, BlockwiseCorrelationIsTheWholeSeriesOne) {
  // A small delay, and delays near either end of the +/- 0.25 s search: the lags that reach
  // furthest into the next and the previous block decide those.
  for (const double delay_s : {0.0211, 0.2, -0.2}) latency_blocks_case(delay_s);
}

TEST(EllipsoidCalibration, MeetsIssueSixTargetOnTheTrueField) {
  // Issue 6's case: full soft iron, hard iron larger than the field, 0.5 % noise per axis, 1 % of
  // samples thrown off by 25 % of the field. The spread the calibration leaves is measured on the
  // true field (noise-free samples through the calibration): noise itself cannot be calibrated
  // away.
  const double B = 0.5;
  Matrix3d S;
  S << 1.10, 0.06, -0.04, 0.06, 0.92, 0.05, -0.04, 0.05, 1.03;
  const Vector3d hard(0.7, -0.4, 0.3);  // |hard| = 0.86 > B
  std::mt19937 rng(19);
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  std::vector<Vector3d> noisy, clean;
  for (int i = 0; i < 20000; ++i) {
    Vector3d u(n(rng), n(rng), n(rng));
    u.normalize();
    clean.push_back(S * (B * u) + hard);
    Vector3d v = clean.back() + 0.005 * B * Vector3d(n(rng), n(rng), n(rng));
    if (u01(rng) < 0.01) v += 0.25 * B * Vector3d(n(rng), n(rng), n(rng)).normalized();
    noisy.push_back(v);
  }
  const Calibration cal = fit_ellipsoid(noisy, B);
  EXPECT_LT((cal.offset - hard).norm(), 0.005 * B);
  double ss = 0;
  for (const auto& c : clean) ss += std::pow(cal.apply(c).norm() / B - 1, 2);
  EXPECT_LT(100 * std::sqrt(ss / static_cast<double>(clean.size())), 0.3);
}

TEST(Attitude, Eq2FlightPathFromNedVelocity) {
  const auto fp = flight_path_from_velocity(100, 100, -50);  // north-east, climbing (down negative)
  EXPECT_NEAR(fp.heading_deg, 45, 1e-12);
  EXPECT_NEAR(fp.pitch_deg, std::atan2(50, std::hypot(100, 100)) * 180 / M_PI, 1e-12);
  EXPECT_NEAR(flight_path_from_velocity(-1, 0, 0).heading_deg, 180, 1e-12);
}

TEST(Attitude, Eqs4To6SpinRateFromTheFieldsRotation) {
  const Vector3d h_n(0.28, -0.07, 0.47);
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.002);
  for (double rate_dps : {-1800.0, 360.0, 1080.0}) {
    std::vector<double> t, y, z;
    for (int i = 0; i < 1000; ++i) {  // 1 s at 1 kHz
      const double ti = i * 1e-3;
      const Vector3d h_b = rotation_nb(rate_dps * ti, 15, 40).transpose() * h_n;
      t.push_back(ti), y.push_back(h_b.y() + noise(rng)), z.push_back(h_b.z() + noise(rng));
    }
    EXPECT_NEAR(spin_rate_dps(t, y, z), rate_dps, 0.002 * std::abs(rate_dps)) << rate_dps;
  }
}

TEST(Attitude, RollWithinHalfADegreeAfterTruthCalibrationAtHmr2300rNoise) {
  // HMR2300R: 1 count = 66.7 uG (datasheet resolution); noise taken as 70 uG per axis, quantised to
  // counts. Table attitudes over the sphere (pitch within +/-60, where eq 3 is well conditioned).
  const Vector3d h_n(0.2818, -0.0719, 0.4710);  // WMM2025 at the default sim site, gauss
  Matrix3d S;
  S << 1.05, 0.03, -0.02, 0.03, 0.97, 0.01, -0.02, 0.01, 1.02;
  const Matrix3d mis = rotation_nb(0.8, -0.5, 1.2);
  const Vector3d hard(0.12, -0.08, 0.05);
  std::mt19937 rng(23);
  std::normal_distribution<double> noise(0, 70e-6);
  std::uniform_real_distribution<double> ang(-180, 180), pitch(-60, 60);
  std::vector<Vector3d> m;
  std::vector<Matrix3d> R;
  std::vector<std::array<double, 3>> att;
  auto counts = [](double g) { return std::round(g * 15000.0) / 15000.0; };
  for (int i = 0; i < 3000; ++i) {
    att.push_back({ang(rng), pitch(rng), ang(rng)});
    R.push_back(rotation_nb(att.back()[0], att.back()[1], att.back()[2]));
    const Vector3d v = S * (mis.transpose() * (R.back().transpose() * h_n)) + hard;
    m.emplace_back(counts(v.x() + noise(rng)), counts(v.y() + noise(rng)),
                   counts(v.z() + noise(rng)));
  }
  const Calibration cal = fit_truth(m, R, h_n);
  double ss = 0;
  for (size_t i = 0; i < m.size(); ++i) {
    const double roll = roll_from_field(cal.apply(m[i]), h_n, att[i][1], att[i][2]);
    ss += std::pow(wrap_deg(roll - att[i][0]), 2);
  }
  EXPECT_LT(std::sqrt(ss / static_cast<double>(m.size())), 0.5);
}

TEST(Filter, NoNaNOutEvenWithNaNInputGapsAndALeadingHole) {
  std::vector<double> t, z;
  for (int i = 0; i < 500; ++i) {
    t.push_back(i < 300 ? i * 0.01 : 10.0 + i * 0.01);  // a 7 s gap restarts the filter
    z.push_back(std::sin(t.back()));
  }
  for (int i = 0; i < 5; ++i) z[i] = std::nan("");  // nothing to start from
  z[100] = z[301] = std::nan("");
  for (bool smooth : {false, true}) {
    const auto r = smooth ? run_smoother(t, z, FilterParams{}) : run_filter(t, z, FilterParams{});
    for (size_t i = 0; i < r.x.size(); ++i)
      ASSERT_TRUE(std::isfinite(r.x[i])) << i << (smooth ? " smoothed" : "");
    EXPECT_GE(r.n_restarts, 1u);
    EXPECT_NEAR(r.x[0], z[5], 0.05);
  }
  std::vector<double> all_nan(50, std::nan("")), tt(50);
  for (int i = 0; i < 50; ++i) tt[i] = i;
  EXPECT_THROW(run_filter(tt, all_nan, FilterParams{}), std::invalid_argument);
}

TEST(Filter, SingerFilterIsConsistentOnSingerData) {
  // Monte Carlo NEES (position, 1 dof): 50 runs drawn from the Singer model with the exact discrete
  // F and Q, filtered with the true parameters and no gate. The run-averaged NEES at each step must
  // lie in the 95 % interval of chi2(50)/50, [32.357, 71.420] / 50, at about 95 % of the steps.
  const double alpha = 1.0, a_max = 5.0, sigma = 0.01, T = 0.01;
  const int runs = 50, steps = 600;
  const auto d = singer_discrete(alpha, T);
  const Eigen::Matrix3d Q = 2 * alpha * (a_max * a_max / 3) * d.Q;
  const Eigen::Matrix3d L = Q.llt().matrixL();
  std::mt19937 rng(31);
  std::normal_distribution<double> n(0, 1);
  std::vector<double> nees_sum(steps, 0.0);
  FilterParams p;
  p.model = Model::kSinger;
  p.alpha_hz = alpha, p.a_max = a_max, p.sigma = sigma, p.gate_sigma = 1e9;
  for (int r = 0; r < runs; ++r) {
    Eigen::Vector3d x(0, 0, 0);
    std::vector<double> t, z, truth;
    for (int k = 0; k < steps; ++k) {
      x = d.F * x + L * Eigen::Vector3d(n(rng), n(rng), n(rng));
      t.push_back(k * T), truth.push_back(x(0)), z.push_back(x(0) + sigma * n(rng));
    }
    const auto f = run_filter(t, z, p);
    for (int k = 0; k < steps; ++k) nees_sum[k] += std::pow(f.x[k] - truth[k], 2) / f.var[k];
  }
  int inside = 0, counted = 0;
  for (int k = 100; k < steps; ++k, ++counted) {  // after the initial transient
    const double m = nees_sum[k] / runs;
    if (m >= 32.357 / runs && m <= 71.420 / runs) ++inside;
  }
  EXPECT_GE(static_cast<double>(inside) / counted, 0.90);
}

// ---- Issue 7's target on bench-like signals ----
namespace {
// A magnetometer axis on the turntable: random trapezoidal moves of all three axes (20..100 deg/s,
// 50..200 deg/s^2, pitch within +-60 deg) with holds of 0.5..3 s between them, 100 Hz, the WMM-like
// field of a mid-latitude site; white noise set for a raw MAE of 2.5 % with 1 % jump points of 25 %
// of |B|. The defaults were tuned on seeds 1..3 of this generator (docs/method.md); the test uses
// others.
struct BenchSignal {
  std::vector<double> t, z, truth;
};
// Noise for a raw MAE of raw_pct with 1 % jump points of 25 % of |B|.
void add_bench_noise(BenchSignal& s, std::mt19937_64& rng, double raw_pct, double b_norm) {
  std::uniform_real_distribution<double> u(0, 1);
  double mean_abs = 0;
  for (double v : s.truth) mean_abs += std::abs(v) / static_cast<double>(s.truth.size());
  const double sigma =
      (raw_pct / 100 * mean_abs - 0.01 * 0.25 * b_norm) / (0.99 * std::sqrt(2 / M_PI));
  std::normal_distribution<double> noise(0, sigma);
  for (double v : s.truth)
    s.z.push_back(u(rng) < 0.01 ? v + (u(rng) < 0.5 ? -0.25 : 0.25) * b_norm : v + noise(rng));
}
// holds = false: the next move starts as soon as one ends (continuous maneuvering).
BenchSignal bench_like_signal(uint64_t seed, double rate_hz = 100, bool holds = true,
                              double raw_pct = 2.5) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  const double dt = 1 / rate_hz;
  std::array<double, 3> pos{0, 0, 0}, tgt{0, 0, 0}, vel{0, 0, 0};
  double hold_until = 1, rate = 0, acc = 0;
  bool moving = false;
  const Vector3d b_n(0.28, -0.03, 0.47);
  BenchSignal s;
  const auto n = static_cast<int>(300 * rate_hz);
  for (int i = 0; i < n; ++i) {
    const double t = i * dt;
    if (!moving && t >= hold_until) {
      moving = true;
      tgt = {-180 + 360 * u(rng), -60 + 120 * u(rng), -180 + 360 * u(rng)};
      rate = 20 + 80 * u(rng);
      acc = 50 + 150 * u(rng);
    }
    if (moving) {
      bool done = true;
      for (int a = 0; a < 3; ++a) {
        const double d = tgt[a] - pos[a];
        if (std::abs(d) < 1e-6 && std::abs(vel[a]) < 1e-6) {
          vel[a] = 0;
          continue;
        }
        done = false;
        const double want =
            std::abs(d) <= vel[a] * vel[a] / (2 * acc) + 1e-9 ? 0 : (d > 0 ? rate : -rate);
        vel[a] += std::clamp(want - vel[a], -acc * dt, acc * dt);
        pos[a] += vel[a] * dt;
        if ((d > 0) != (tgt[a] - pos[a] > 0)) pos[a] = tgt[a], vel[a] = 0;
      }
      if (done) moving = false, hold_until = t + (holds ? 0.5 + 2.5 * u(rng) : 0);
    }
    s.t.push_back(t);
    s.truth.push_back((rotation_nb(pos[0], pos[1], pos[2]).transpose() * b_n)(0));
  }
  add_bench_noise(s, rng, raw_pct, b_n.norm());
  return s;
}
double mae_pct(const std::vector<double>& x, const std::vector<double>& truth) {
  double e = 0, m = 0;
  for (size_t i = 0; i < x.size(); ++i) e += std::abs(x[i] - truth[i]), m += std::abs(truth[i]);
  return 100 * e / m;
}
}  // namespace

TEST(Filter, BeatsThePaperOnBenchLikeSignals) {
  // Li et al. 2023: 2.3661 % -> 0.5926 % (x3.99). Issue 7: causal current >= 3x, smoother >= 4x.
  for (uint64_t seed : {11, 12, 13}) {
    const auto s = bench_like_signal(seed);
    const double raw = mae_pct(s.z, s.truth);
    EXPECT_NEAR(raw, 2.5, 0.15) << seed;
    const auto causal = run_filter(s.t, s.z, FilterParams{});
    const auto smooth = run_smoother(s.t, s.z, FilterParams{});
    FilterParams single;
    single.hold_mode = false;
    const auto paper = run_filter(s.t, s.z, single);
    const double r_causal = raw / mae_pct(causal.x, s.truth);
    const double r_smooth = raw / mae_pct(smooth.x, s.truth);
    const double r_single = raw / mae_pct(paper.x, s.truth);
    EXPECT_GE(r_causal, 3.0) << seed;
    EXPECT_GE(r_smooth, 4.0) << seed;
    EXPECT_GT(r_causal, r_single + 0.5) << seed;  // the IMM's modes are what carry it past 3x
    EXPECT_EQ(causal.n_restarts, 0u) << seed;     // never lost: no gate-driven restart
    EXPECT_NEAR(causal.mean_nis, 1.0, 0.25) << seed;
    double worst = 0, nees = 0, nees_single = 0;
    for (size_t i = 0; i < s.t.size(); ++i) {
      worst = std::max(worst, std::abs(causal.x[i] - s.truth[i]));
      nees += std::pow(causal.x[i] - s.truth[i], 2) / causal.var[i];
      nees_single += std::pow(paper.x[i] - s.truth[i], 2) / paper.var[i];
    }
    nees /= static_cast<double>(s.t.size());
    nees_single /= static_cast<double>(s.t.size());
    EXPECT_LT(worst, 0.1) << seed;        // gauss: never diverges
    EXPECT_NEAR(nees, 1.0, 0.2) << seed;  // its variance is honest against the truth
    EXPECT_NEAR(nees_single, 1.0, 0.3) << seed;
    std::printf(
        "seed %llu: raw %.3f %%, causal %.2fx (NEES %.2f), smoother %.2fx, single current %.2fx "
        "(NEES %.2f)\n",
        static_cast<unsigned long long>(seed), raw, r_causal, nees, r_smooth, r_single,
        nees_single);
  }
}

TEST(Filter, BeatsThreeTimesOnContinuousManeuveringWithJumpPoints) {
  // Issue 30: the bench-like moves with no hold between them (the next move starts as one ends),
  // 1 % jump points: causal >= 3x. The cruise mode carries it (the hold and full modes alone gave
  // 2.81..3.15x on seeds 1..6 and 11..13; this one 3.03..3.40x, docs/method.md).
  for (uint64_t seed : {11, 12, 13}) {
    const auto s = bench_like_signal(seed, 100, false);
    const double raw = mae_pct(s.z, s.truth);
    EXPECT_NEAR(raw, 2.5, 0.15) << seed;
    const auto causal = run_filter(s.t, s.z, FilterParams{});
    FilterParams single;
    single.hold_mode = false;
    const double r_causal = raw / mae_pct(causal.x, s.truth);
    const double r_single = raw / mae_pct(run_filter(s.t, s.z, single).x, s.truth);
    double nees = 0;
    for (size_t i = 0; i < s.t.size(); ++i)
      nees += std::pow(causal.x[i] - s.truth[i], 2) / causal.var[i];
    nees /= static_cast<double>(s.t.size());
    EXPECT_GE(r_causal, 3.0) << seed;
    EXPECT_GT(r_causal, r_single + 0.3) << seed;
    EXPECT_EQ(causal.n_restarts, 0u) << seed;
    EXPECT_NEAR(nees, 1.0, 0.2) << seed;
    std::printf("continuous, seed %llu: raw %.3f %%, causal %.2fx (NEES %.2f), single %.2fx\n",
                static_cast<unsigned long long>(seed), raw, r_causal, nees, r_single);
  }
}

namespace {
// Continuous maneuvering with an acceleration known in closed form: four sines of 0.05..0.8 Hz
// (0.1..0.3 G each, 0.1 G offset) for 300 s, noise and jump points as on the bench-like signal.
BenchSignal sines_signal(uint64_t seed, double rate_hz, double raw_pct,
                         std::vector<double>* accel) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::array<double, 4> amp{}, w_rad_s{}, phase{};
  for (size_t k = 0; k < 4; ++k)
    amp[k] = 0.1 + 0.2 * u(rng), w_rad_s[k] = 2 * M_PI * (0.05 + 0.75 * u(rng)),
    phase[k] = 2 * M_PI * u(rng);
  BenchSignal s;
  for (int i = 0; i < static_cast<int>(300 * rate_hz); ++i) {
    const double t = i / rate_hz;
    double v = 0.1, a = 0;
    for (size_t k = 0; k < 4; ++k) {
      v += amp[k] * std::sin(w_rad_s[k] * t + phase[k]);
      a -= amp[k] * w_rad_s[k] * w_rad_s[k] * std::sin(w_rad_s[k] * t + phase[k]);
    }
    s.t.push_back(t), s.truth.push_back(v), accel->push_back(std::abs(a));
  }
  add_bench_noise(s, rng, raw_pct, 0.55);
  return s;
}
double p99_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(0.99 * static_cast<double>(v.size() - 1))];
}
}  // namespace

TEST(Filter, PeakAccelerationIsEstimatedRightFrom10To200HzAtEveryNoiseLevel) {
  // Issue 15: at 100 Hz with 1 % jump points the old rule (1.5 x the 99th percentile of a 0.1 s
  // moving average's second difference) gave a_max 15x the signal's true peak; its percentile was
  // 4.2x the true one on these sines at 50 Hz. The estimate must follow the true 99th percentile
  // of |x''| for continuous maneuvering (sines; trapezoidal moves without holds, whose acceleration
  // is measured on the noise-free signal), at 10..200 Hz and 1..5 % raw MAE.
  for (double rate_hz : {10.0, 50.0, 100.0, 200.0})
    for (double raw_pct : {1.0, 2.5, 5.0})
      for (int kind = 0; kind < 2; ++kind) {
        std::vector<double> accel;
        const BenchSignal s = kind == 0 ? sines_signal(21, rate_hz, raw_pct, &accel)
                                        : bench_like_signal(21, rate_hz, false, raw_pct);
        if (kind == 1)
          for (size_t i = 1; i + 1 < s.truth.size(); ++i)
            accel.push_back(std::abs(s.truth[i + 1] - 2 * s.truth[i] + s.truth[i - 1]) * rate_hz *
                            rate_hz);
        const double true_p99 = p99_of(accel);
        const FilterResult f = run_filter(s.t, s.z, FilterParams{});
        const PeakAcceleration pk = estimate_peak_acceleration(s.t, s.z, f.used.sigma);
        const double ratio = pk.p99 / true_p99;
        const double raw = mae_pct(s.z, s.truth), filtered = mae_pct(f.x, s.truth);
        std::printf(
            "%-6s %3.0f Hz raw %.1f %%: p99 |x''| %.3g G/s^2 estimated %.3g (%.2fx, %.2g s "
            "window), a_max %.3g; MAE %.2fx, %zu restarts\n",
            kind == 0 ? "sines" : "moves", rate_hz, raw, true_p99, pk.p99, ratio, pk.window_s,
            f.used.a_max, raw / filtered, f.n_restarts);
        // The trapezoids' acceleration comes in bursts of 0.1..2 s; where the noise needs a long
        // window (10 Hz, 5 %: 1.6 s) the window averages the bursts down: 0.41x.
        EXPECT_GT(ratio, kind == 0 ? 0.75 : 0.35) << rate_hz << " Hz " << raw_pct << " % " << kind;
        EXPECT_LT(ratio, 1.25) << rate_hz << " Hz " << raw_pct << " % kind " << kind;
        EXPECT_DOUBLE_EQ(f.used.a_max, std::max(4 * pk.p99, 10 * f.used.sigma));
        if (rate_hz >= 50) {  // at 10 Hz it gains nothing here (docs/method.md)
          EXPECT_GT(raw / filtered, 1.5) << rate_hz << " Hz " << raw_pct;
        }
      }
}

namespace {
// A host stamping lines as it reads them (issue 30: a public HMC5883L log of receipt times had a
// median interval of 3.3 ms and a quarter of them over 19 ms): the sensor samples on its clock,
// the reader wakes every ~53 ms (exponential, at least 10 ms) and stamps what waits 3.3 ms apart.
std::vector<double> receipt_times(const std::vector<double>& sample_t, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::exponential_distribution<double> wait(1 / 0.043);
  std::normal_distribution<double> line(3.3e-3, 0.4e-3);
  std::vector<double> r;
  double wake = 0.01;
  size_t i = 0;
  while (i < sample_t.size()) {
    double at = wake;
    for (; i < sample_t.size() && sample_t[i] + 1e-3 <= wake; ++i) {
      r.push_back(std::max(at, r.empty() ? 0.0 : r.back() + 1e-4));
      at = r.back() + std::max(0.5e-3, line(rng));
    }
    wake = std::max(at, wake) + 0.010 + wait(rng);
  }
  return r;
}
}  // namespace

TEST(Timing, ReceiptTimesAreFoundAndTheFilterRunsOnTheSensorsGrid) {
  for (uint64_t seed : {31, 32, 33}) {
    BenchSignal s = bench_like_signal(seed, 75, true, 1.0);
    const std::vector<double> stamped = receipt_times(s.t, seed);
    ASSERT_EQ(stamped.size(), s.t.size());
    const TimingReport rep = inspect_timing(stamped);
    EXPECT_TRUE(rep.bursty) << seed;
    EXPECT_LT(rep.median_interval_s, 5e-3) << seed;
    EXPECT_GT(rep.share_long, 0.15) << seed;
    // A sensor's own clock is not mistaken for one: exact, jittered 5 %, or with 1 % lost.
    EXPECT_FALSE(inspect_timing(s.t).bursty);
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> jitter(0, 0.05 / 75);
    std::uniform_real_distribution<double> u(0, 1);
    std::vector<double> jittered, lossy;
    for (double t : s.t) {
      jittered.push_back(t + jitter(rng));
      if (u(rng) > 0.01) lossy.push_back(t);
    }
    EXPECT_FALSE(inspect_timing(jittered).bursty);
    EXPECT_FALSE(inspect_timing(lossy).bursty);

    const double raw = mae_pct(s.z, s.truth);
    const FilterResult truly = run_filter(s.t, s.z, FilterParams{});
    const double on_truth = raw / mae_pct(truly.x, s.truth);
    const FilterResult as_stamped = run_filter(stamped, s.z, FilterParams{});
    const Regridded g = regrid(stamped);
    const FilterResult on_grid = run_filter(g.t_s, s.z, FilterParams{});
    const double r_stamped = raw / mae_pct(as_stamped.x, s.truth);
    const double r_grid = raw / mae_pct(on_grid.x, s.truth);
    std::printf(
        "seed %llu: median %.2f ms, mean %.2f ms, %.0f %% long; as stamped %.2fx with %zu "
        "restarts; on the grid %.2fx, %zu restarts (true times %.2fx, %zu); %s\n",
        static_cast<unsigned long long>(seed), 1e3 * rep.median_interval_s,
        1e3 * rep.mean_interval_s, 100 * rep.share_long, r_stamped, as_stamped.n_restarts, r_grid,
        on_grid.n_restarts, on_truth, truly.n_restarts, g.note.c_str());
    EXPECT_GT(as_stamped.n_restarts, 50u) << seed;  // the storm the issue saw
    EXPECT_EQ(g.segments, 1u) << seed;
    EXPECT_NEAR(1 / g.interval_s, 75, 0.05) << seed;
    EXPECT_LE(on_grid.n_restarts, truly.n_restarts + 1) << seed;  // the true times' own, no storm
    EXPECT_GT(r_grid, 1.0) << seed;                               // never worse than raw
    EXPECT_GT(r_grid, 0.9 * on_truth) << seed;                    // nearly what the true times give
    EXPECT_GT(r_grid, r_stamped) << seed;
    // The grid is the sensor's clock, shifted by the link's mean delay.
    double worst = 0;
    const double shift = g.t_s[0] - s.t[0];
    for (size_t i = 0; i < s.t.size(); ++i)
      worst = std::max(worst, std::abs(g.t_s[i] - s.t[i] - shift));
    EXPECT_LT(worst, 1 / 75.0) << seed;  // within a sample over 300 s
  }
  // A real gap (the link gone for 2 s) splits the grid there; stamps that repeat are receipt times.
  std::vector<double> t;
  for (int i = 0; i < 300; ++i) t.push_back(i / 100.0 + (i >= 150 ? 2.0 : 0.0));
  const Regridded two = regrid(t);
  EXPECT_EQ(two.segments, 2u);
  EXPECT_NEAR(two.t_s[150] - two.t_s[149], 2.01, 1e-9);
  t[10] = t[9];
  EXPECT_TRUE(inspect_timing(t).bursty);
  EXPECT_THROW(regrid(std::vector<double>{0.0, 1.0}), std::invalid_argument);
}

// The soft iron broken into what a datasheet states: with S = matrix^-1, axis y's gain 0.9 and
// its sensing direction turned 1 deg towards x (by hand: scale factors 1.1, 0.9, 1.0; the x-y pair
// 1 deg off orthogonal, the others 0), the whole turned by a misalignment, which changes neither.
TEST(SoftIronParts, ScaleFactorsAndNonOrthogonalityOfAKnownSensor) {
  const double d = 1.0 * M_PI / 180;
  Matrix3d S;
  S << 1.1, 0, 0, 0.9 * std::sin(d), 0.9 * std::cos(d), 0, 0, 0, 1.0;
  const Vector3d h_n(0.2, 0.02, 0.45), b(0.05, -0.03, 0.1);
  const Matrix3d mis = rotation_nb(2.0, -1.0, 3.0);
  std::vector<Vector3d> m;
  std::vector<Matrix3d> R;
  for (int i = 0; i < 300; ++i) {
    R.push_back(rotation_nb(i * 37.0, std::fmod(i * 23.0, 160.0) - 80, i * 71.0));
    m.push_back(S * mis.transpose() * R.back().transpose() * h_n + b);
  }
  const SoftIronParts p = soft_iron_parts(fit_truth(m, R, h_n));
  EXPECT_NEAR(p.scale_factors.x(), 1.1, 1e-9);
  EXPECT_NEAR(p.scale_factors.y(), 0.9, 1e-9);
  EXPECT_NEAR(p.scale_factors.z(), 1.0, 1e-9);
  EXPECT_NEAR(p.non_orthogonality_deg.x(), 1.0, 1e-7);  // xy
  EXPECT_NEAR(p.non_orthogonality_deg.y(), 0.0, 1e-7);  // xz
  EXPECT_NEAR(p.non_orthogonality_deg.z(), 0.0, 1e-7);  // yz
  const nlohmann::json j = to_json(fit_truth(m, R, h_n));
  EXPECT_NEAR(j.at("non_orthogonality_deg").at("xy").get<double>(), 1.0, 1e-7);
  EXPECT_NEAR(j.at("scale_factors").at(1).get<double>(), 0.9, 1e-9);
  ASSERT_TRUE(j.contains("offset_sigma"));
}

// The fitted parameters' 1 sigma (from each fit's covariance) against their spread over 400 fits
// of the same sensor with fresh white noise: a Monte Carlo. The spread of 400 draws is known to
// about 3.5 % (1/sqrt(2N)), so 20 % is 5 of its sigmas; a sigma off by sqrt(n) or by the residuals'
// scale would be far out.
TEST(CalibrationUncertainty, EachFitsSigmaMatchesAMonteCarloOverTheNoise) {
  Matrix3d S;
  S << 1.06, 0.02, -0.01, 0.015, 0.95, 0.012, -0.02, 0.01, 1.03;
  const Vector3d b(0.12, -0.08, 0.05), h_n(0.21, -0.03, 0.44);
  const double noise_gauss = 3e-3;
  constexpr int kTrials = 400, kSamples = 1200;
  for (const std::string method : {"truth", "ellipsoid"}) {
    SCOPED_TRACE(method);
    std::mt19937 rng(11);
    std::normal_distribution<double> noise(0, noise_gauss);
    std::uniform_real_distribution<double> u(-1, 1);
    // One set of orientations for every trial (as a profile is), fresh noise each.
    std::vector<Matrix3d> R;
    for (int i = 0; i < kSamples; ++i)
      R.push_back(rotation_nb(180 * u(rng), std::asin(u(rng)) * 180 / M_PI, 180 * u(rng)));
    std::array<std::vector<double>, 9> est;  // offset x y z, scale factors, non-orthogonality
    Eigen::Matrix<double, 9, 1> sigma_sum = Eigen::Matrix<double, 9, 1>::Zero();
    for (int trial = 0; trial < kTrials; ++trial) {
      std::vector<Vector3d> m;
      for (const auto& Ri : R)
        m.push_back(S * Ri.transpose() * h_n + b + Vector3d(noise(rng), noise(rng), noise(rng)));
      const Calibration c = method == "truth" ? fit_truth(m, R, h_n) : fit_ellipsoid(m, h_n.norm());
      const SoftIronParts p = soft_iron_parts(c);
      ASSERT_TRUE(p.offset_sigma && p.scale_factors_sigma && p.non_orthogonality_sigma_deg);
      for (int k = 0; k < 3; ++k) {
        est[k].push_back(c.offset(k));
        est[3 + k].push_back(p.scale_factors(k));
        est[6 + k].push_back(p.non_orthogonality_deg(k));
        sigma_sum(k) += (*p.offset_sigma)(k);
        sigma_sum(3 + k) += (*p.scale_factors_sigma)(k);
        sigma_sum(6 + k) += (*p.non_orthogonality_sigma_deg)(k);
      }
    }
    const char* names[9] = {"offset x", "offset y",    "offset z",    "scale x",    "scale y",
                            "scale z",  "non-orth xy", "non-orth xz", "non-orth yz"};
    for (int k = 0; k < 9; ++k) {
      double mean = 0, ss = 0;
      for (double v : est[k]) mean += v;
      mean /= kTrials;
      for (double v : est[k]) ss += (v - mean) * (v - mean);
      const double spread = std::sqrt(ss / (kTrials - 1)), stated = sigma_sum(k) / kTrials;
      EXPECT_NEAR(stated / spread, 1.0, 0.2)
          << names[k] << ": stated " << stated << ", spread " << spread;
    }
  }
}

// The heading error by hand: a level compass pointing magnetic east (yaw 90 deg, no declination)
// sees the horizontal field along -y, 0.2 G; a hard iron of 0.05 G on x turns its reading to
// atan2(0.2, 0.05) = 75.96 deg, 14.04 deg short. The same reading tilted by the table (roll 30,
// pitch -20) and compensated with the truth tilt gives the same error; the reference field's own
// reading gives none, with or without a declination.
TEST(Attitude, HeadingErrorOfAHardIronOnALevelAndATiltedCompass) {
  const Vector3d h_n(0.2, 0.0, 0.45);
  const Vector3d level = rotation_nb(0, 0, 90).transpose() * h_n + Vector3d(0.05, 0, 0);
  EXPECT_NEAR(tilt_compensated_heading_deg(level, 0, 0), 75.963756532, 1e-6);
  EXPECT_NEAR(heading_error_deg(level, 0, 0, 90, h_n), -14.036243468, 1e-6);
  const Matrix3d tilt = rotation_nb(30, -20, 0);
  EXPECT_NEAR(heading_error_deg(tilt.transpose() * level, 30, -20, 90, h_n), -14.036243468, 1e-6);
  const Vector3d h_decl(0.19, 0.06, 0.45);  // declination 17.5 deg east
  for (const double yaw : {-170.0, -45.0, 0.0, 120.0, 179.0})
    EXPECT_NEAR(
        heading_error_deg(rotation_nb(10, 40, yaw).transpose() * h_decl, 10, 40, yaw, h_decl), 0.0,
        1e-9);
}
