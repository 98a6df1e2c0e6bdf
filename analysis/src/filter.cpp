#include "hilbench/analysis/filter.hpp"
#include "hilbench/core/lookup.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace hilbench::analysis {

using Eigen::Matrix3d;
using Eigen::Vector3d;

constexpr const char* const kModelNames[] = {"current", "singer", "ca", "cv"};
static_assert(std::size(kModelNames) == static_cast<size_t>(Model::kCv) + 1,
              "one entry per enumerator");

Model parse_model(const std::string& name) {
  if (auto m = core::index_of<Model>(kModelNames, name)) return *m;
  throw std::invalid_argument("model '" + name + "': expected current, singer, ca or cv");
}

const char* model_name(Model m) {
  return core::at(kModelNames, m, "?");
}

namespace {

constexpr double kFourMinusPiOverPi = (4.0 - M_PI) / M_PI;

// Series in x = alpha*T that stay exact where the closed forms cancel catastrophically.
// g1 = (1 - e^-x)/x, g2 = (x - 1 + e^-x)/x^2, g3 = (g1 - 1 + x/2)/x^2.
void phi_functions(double x, double& g1, double& g2, double& g3) {
  if (x > 0.5) {
    const double em = std::exp(-x);
    g1 = (1 - em) / x;
    g2 = (x - 1 + em) / (x * x);
    g3 = (g1 - 1 + x / 2) / (x * x);
    return;
  }
  // sum_k (-x)^k / (k+j)!
  double term1 = 1.0, term2 = 0.5, term3 = 1.0 / 6.0;
  g1 = g2 = g3 = 0;
  for (int k = 0; k < 24; ++k) {
    g1 += term1, g2 += term2, g3 += term3;
    term1 *= -x / (k + 2), term2 *= -x / (k + 3), term3 *= -x / (k + 4);
  }
}

// Gauss-Legendre, 8 points on [-1, 1].
constexpr double kGlX[4] = {0.1834346424956498, 0.5255324099163290, 0.7966664774136267,
                            0.9602898564975363};
constexpr double kGlW[4] = {0.3626837833783620, 0.3137066458778873, 0.2223810344533745,
                            0.1012285362903763};

Matrix3d white_jerk_q(double T) {
  const double T2 = T * T, T3 = T2 * T, T4 = T3 * T, T5 = T4 * T;
  Matrix3d Q;
  Q << T5 / 20, T4 / 8, T3 / 6, T4 / 8, T3 / 3, T2 / 2, T3 / 6, T2 / 2, T;
  return Q;
}

// In place: v is reordered (a long series' copy is what a long run's memory feels).
double median_in_place(std::vector<double>& v) {
  if (v.empty()) return 0;
  auto mid = v.begin() + static_cast<long>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

double percentile_in_place(std::vector<double>& v, double p) {
  if (v.empty()) return 0;
  auto it = v.begin() + static_cast<long>(p * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), it, v.end());
  return *it;
}

}  // namespace

double median_interval(std::span<const double> t) {
  std::vector<double> dts;
  dts.reserve(t.size());
  for (size_t i = 1; i < t.size(); ++i) dts.push_back(t[i] - t[i - 1]);
  return median_in_place(dts);
}

namespace {

struct StepRecord {
  Vector3d x_pred, x_post;
  Matrix3d P_pred, P_post, F;
  bool restart;
  bool valid;  // the filter held an estimate after this step
};

// The forward pass over a series; `records` (optional) keeps what the smoother needs.
FilterResult forward(const std::vector<double>& t, const std::vector<double>& z,
                     const FilterParams& p, std::vector<StepRecord>* records) {
  const size_t n = t.size();
  FilterResult res;
  res.used = p;
  res.x.resize(n);
  res.var.resize(n);
  res.rejected.assign(n, 0);
  CausalFilter f(p, p.gap_factor * std::max(median_interval(t), 1e-12));
  size_t first = n;
  for (size_t k = 0; k < n; ++k) {
    const CausalFilter::Output o = f.update(t[k], z[k]);
    res.x[k] = o.x;
    res.var[k] = o.var;
    res.rejected[k] = o.rejected;
    if (o.valid && first == n) first = k;
    if (!o.valid) res.x[k] = std::nan("");
    if (records)
      records->push_back({f.x_pred(), f.x_post(), f.P_pred(), f.P_post(), f.F(),
                          o.restarted || !o.valid, o.valid});
  }
  res.n_rejected = f.rejected();
  res.n_restarts = f.restarts();
  res.mean_nis = f.mean_nis();
  // Never NaN out: rows with no estimate (before the first finite measurement, or after a gap until
  // the next one) take the nearest estimate, earlier first.
  if (first == n)
    throw std::invalid_argument("no finite measurement in the column: nothing to filter");
  for (size_t k = 0; k < first; ++k) res.x[k] = res.x[first], res.var[k] = res.var[first];
  for (size_t k = first + 1; k < n; ++k)
    if (!std::isfinite(res.x[k])) res.x[k] = res.x[k - 1], res.var[k] = res.var[k - 1];
  return res;
}

void check_series(std::span<const double> t, std::span<const double> z) {
  if (t.size() != z.size()) throw std::invalid_argument("time and value columns differ in length");
  if (t.size() < 10)
    throw std::invalid_argument("at least 10 samples are needed, got " + std::to_string(t.size()));
  for (size_t i = 0; i < t.size(); ++i) {
    if (!std::isfinite(t[i]))
      throw std::invalid_argument("row " + std::to_string(i + 1) + ": time is not finite");
    if (i && !(t[i] > t[i - 1])) {
      char b[160];
      std::snprintf(b, sizeof b,
                    "row %zu: time %.9g s is not after the previous row's %.9g s "
                    "(timestamps must increase strictly)",
                    i + 1, t[i], t[i - 1]);
      throw std::invalid_argument(b);
    }
  }
}

}  // namespace

SingerDiscrete singer_discrete(double alpha, double T) {
  SingerDiscrete d;
  const double x = alpha * T;
  double g1, g2, g3;
  phi_functions(x, g1, g2, g3);
  d.F << 1, T, T * T * g2, 0, 1, T * g1, 0, 0, std::exp(-x);
  d.U << T * T * x * g3, T * x * g2, -std::expm1(-x);
  if (x > 0.5) {
    // Closed forms (docs/paper-notes.md, "Filter").
    const double a = alpha, e1 = std::exp(-x), e2 = std::exp(-2 * x);
    const double a2 = a * a, a3 = a2 * a, a4 = a3 * a, a5 = a4 * a;
    const double q11 = (1 - e2 + 2 * x + 2 * x * x * x / 3 - 2 * x * x - 4 * x * e1) / (2 * a5);
    const double q12 = (x - (1 - e1)) * (x - (1 - e1)) / (2 * a4);
    const double q13 = (1 - e2 - 2 * x * e1) / (2 * a3);
    const double q22 = (2 * x - 4 * (1 - e1) + (1 - e2)) / (2 * a3);
    const double q23 = (1 - e1) * (1 - e1) / (2 * a2);
    const double q33 = (1 - e2) / (2 * a);
    d.Q << q11, q12, q13, q12, q22, q23, q13, q23, q33;
    return d;
  }
  // Q = integral over [0, T] of phi phi^T, phi(tau) = [tau^2 g2(a tau), tau g1(a tau), e^(-a tau)]:
  // smooth on the interval, so 8-point Gauss-Legendre is exact to rounding for a*T <= 0.5.
  d.Q.setZero();
  for (int i = 0; i < 4; ++i)
    for (int sgn = -1; sgn <= 1; sgn += 2) {
      const double tau = 0.5 * T * (1 + sgn * kGlX[i]);
      double h1, h2, h3;
      phi_functions(alpha * tau, h1, h2, h3);
      const Vector3d phi(tau * tau * h2, tau * h1, std::exp(-alpha * tau));
      d.Q += (0.5 * T * kGlW[i]) * phi * phi.transpose();
    }
  return d;
}

CausalFilter::CausalFilter(const FilterParams& params, double gap_s)
    : p_(params),
      gap_s_(gap_s),
      R_(params.sigma * params.sigma),
      sig_m2_(params.a_max * params.a_max / 3.0),
      imm_(params.model == Model::kCurrent && params.hold_mode) {}

namespace {
// IMM constants, chosen on bench-like signals (docs/method.md): the mean sojourn in each mode
// (hold, cruise, full), the cruise mode's a_max as a share of the full one's, and the stationary
// model's position random walk (per second, in units of the measurement variance): slow enough to
// average a whole hold, fast enough that the variance stays honest (NEES ~1; at 1e-3 the error is
// 3 % smaller but the variance understated 1.6x).
constexpr std::array<double, 3> kSojournS = {20.0, 2.0, 2.0};
constexpr double kCruiseShare = 0.03, kHoldWalk = 1e-1;
}  // namespace

// The innovation gate: a jump point is rejected (counted); max_rejects in a row are a real step,
// and the filter starts again from the measurement (o then holds the restart's output).
CausalFilter::Gate CausalFilter::gate(double nis, double z, Output& o) {
  if (nis <= p_.gate_sigma * p_.gate_sigma) {
    rejects_in_row_ = 0;
    nis_sum_ += nis;
    ++nis_n_;
    return Gate::kAccept;
  }
  if (rejects_in_row_ < p_.max_rejects) {
    o.rejected = true;
    ++n_rejected_;
    ++rejects_in_row_;
    return Gate::kReject;
  }
  ++n_restarts_;
  init_at(z);
  o.restarted = true;
  o.x = x_(0);
  o.var = P_(0, 0);
  return Gate::kRestart;
}

// Three modes mixed each step (IMM): the stationary hold model (x constant, no velocity), the
// current model at kCruiseShare of a_max and at the full a_max. A mode is left with the
// probability its sojourn gives, to either other alike. The gate and the output use the mixture.
CausalFilter::Output CausalFilter::update_imm(double T, double z, bool have) {
  Output o;
  o.valid = true;
  std::array<std::array<double, kModes>, kModes> to{};  // to[i][j]: from mode i into mode j
  for (size_t i = 0; i < kModes; ++i) {
    const double stay = std::exp(-T / kSojournS[i]);
    for (size_t j = 0; j < kModes; ++j) to[i][j] = i == j ? stay : (1 - stay) / (kModes - 1);
  }
  std::array<double, kModes> c{};  // each mode's prior weight
  for (size_t j = 0; j < kModes; ++j)
    for (size_t i = 0; i < kModes; ++i) c[j] += to[i][j] * mu_[i];
  std::array<Vector3d, kModes> xp;
  std::array<Matrix3d, kModes> Pp;
  for (size_t j = 0; j < kModes; ++j) {
    // Mixing: each mode starts from the blend of all posteriors, weighted by where it came from.
    std::array<double, kModes> w{};
    Vector3d x0 = Vector3d::Zero();
    for (size_t i = 0; i < kModes; ++i) x0 += (w[i] = to[i][j] * mu_[i] / c[j]) * xm_[i];
    Matrix3d P0 = Matrix3d::Zero();
    for (size_t i = 0; i < kModes; ++i) {
      const Vector3d d = xm_[i] - x0;
      P0 += w[i] * (Pm_[i] + d * d.transpose());
    }
    if (j == 0) {  // hold: keeps the position, forgets velocity and acceleration
      xp[j] = Vector3d(x0(0), 0, 0);
      Pp[j] = Matrix3d::Zero();
      Pp[j](0, 0) = P0(0, 0) + kHoldWalk * R_ * T;
      continue;
    }
    const double a_max = j == 1 ? kCruiseShare * p_.a_max : p_.a_max;
    const double room = std::max(a_max - std::abs(x0(2)), 0.2 * a_max);
    xp[j].noalias() = F_ * x0;
    Pp[j].noalias() = F_ * P0 * F_.transpose();
    Pp[j] += (q_scale_ * kFourMinusPiOverPi * room * room) * Q_unit_;
  }
  x_pred_ = xp[2];
  P_pred_ = Pp[2];
  double xc = 0, Sc = R_;
  for (size_t j = 0; j < kModes; ++j) xc += c[j] * xp[j](0);
  for (size_t j = 0; j < kModes; ++j)
    Sc += c[j] * (Pp[j](0, 0) + (xp[j](0) - xc) * (xp[j](0) - xc));
  std::array<double, kModes> mu = c;
  if (have) {
    const double nu = z - xc;
    const Gate g = gate(nu * nu / Sc, z, o);
    if (g == Gate::kRestart) return o;
    if (g == Gate::kAccept) {
      // Every mode updated; their weights from their innovations' likelihoods.
      std::array<double, kModes> l{};
      double l_sum = 0;
      for (size_t j = 0; j < kModes; ++j) {
        const double S = Pp[j](0, 0) + R_, nu_j = z - xp[j](0);
        const Vector3d p0 = Pp[j].col(0);
        const Vector3d K = p0 / S;
        xp[j] += K * nu_j;
        Pp[j] -= K * p0.transpose() + p0 * K.transpose();
        Pp[j] += S * (K * K.transpose());
        l[j] = c[j] * std::exp(-0.5 * nu_j * nu_j / S) / std::sqrt(S);
        l_sum += l[j];
      }
      if (l_sum > 0 && std::isfinite(l_sum))
        for (size_t j = 0; j < kModes; ++j) mu[j] = l[j] / l_sum;
    }
  }
  // No mode's weight reaches zero: each must be able to take over within a few samples.
  double mu_sum = 0;
  for (double& m : mu) mu_sum += (m = std::max(m, 1e-6));
  o.x = 0;
  for (size_t j = 0; j < kModes; ++j) {
    mu_[j] = mu[j] / mu_sum;
    o.x += mu_[j] * xp[j](0);
  }
  o.var = 0;
  for (size_t j = 0; j < kModes; ++j)
    o.var += mu_[j] * (Pp[j](0, 0) + (xp[j](0) - o.x) * (xp[j](0) - o.x));
  xm_ = xp, Pm_ = Pp;
  x_ = xp[2], P_ = Pp[2];
  return o;
}

void CausalFilter::init_at(double z) {
  x_ << z, 0, 0;
  const double v0 = p_.a_max / std::max(p_.alpha_hz, 0.1);
  P_ = Vector3d(R_, v0 * v0, p_.a_max * p_.a_max).asDiagonal();
  if (p_.model == Model::kCv) P_(2, 2) = 0;
  // The moving modes start as the single filter does, the hold mode from the measurement alone.
  xm_ = {Vector3d(z, 0, 0), x_, x_};
  Pm_ = {Matrix3d::Zero(), P_, P_};
  Pm_[0](0, 0) = R_;
  mu_ = {1.0 / 3, 1.0 / 3, 1.0 / 3};
  initialised_ = true;
  rejects_in_row_ = 0;
}

// The step matrices for interval T, cached: intervals between timestamps as written (10 significant
// digits) jitter by up to ~2e-6 relative at 154 Hz, so a steady rate would miss an exact cache at
// every step (a fifth of the analysis time). Matrices of intervals within 1e-5 relative differ by
// as little, four orders of magnitude below the measurement noise's effect.
void CausalFilter::set_step(double T) {
  if (std::abs(T - T_) <= 1e-5 * T_) return;
  T_ = T;
  switch (p_.model) {
    case Model::kCurrent: {
      const SingerDiscrete s = singer_discrete(p_.alpha_hz, T);
      F_ = s.F;
      F_.col(2) += s.U;  // x_k+1 = F x_k + U abar with abar = x_k(2): the input folds into F
      Q_unit_ = s.Q;
      q_scale_ = 2 * p_.alpha_hz;  // times the adaptive variance, per step
      break;
    }
    case Model::kSinger: {
      const SingerDiscrete s = singer_discrete(p_.alpha_hz, T);
      F_ = s.F;
      Q_unit_ = s.Q;
      q_scale_ = 2 * p_.alpha_hz * sig_m2_;
      break;
    }
    case Model::kCa:
      F_ << 1, T, T * T / 2, 0, 1, T, 0, 0, 1;
      Q_unit_ = white_jerk_q(T);
      q_scale_ = 2 * p_.alpha_hz * sig_m2_;
      break;
    case Model::kCv:
      F_ << 1, T, 0, 0, 1, 0, 0, 0, 0;
      Q_unit_ << T * T * T / 3, T * T / 2, 0, T * T / 2, T, 0, 0, 0, 0;
      q_scale_ = sig_m2_ / std::max(p_.alpha_hz, 1e-6);
      break;
  }
}

CausalFilter::Output CausalFilter::update(double t_s, double z) {
  Output o;
  const bool have = std::isfinite(z);
  const double T = t_s - t_last_;
  t_last_ = t_s;
  if (initialised_ && T > gap_s_) {
    ++n_restarts_;
    initialised_ = false;
    o.restarted = true;
  }
  if (!initialised_) {
    if (have) init_at(z);
    x_pred_ = x_;
    P_pred_ = P_;
    o.valid = initialised_;
    o.x = x_(0);
    o.var = P_(0, 0);
    return o;
  }
  set_step(T);
  if (imm_) return update_imm(T, z, have);
  double q = q_scale_;
  if (p_.model == Model::kCurrent) {
    // Current mean acceleration = last estimate; adaptive variance from its distance to a_max,
    // floored at 20 % of a_max so the filter never becomes certain of its acceleration.
    const double room = std::max(p_.a_max - std::abs(x_(2)), 0.2 * p_.a_max);
    q *= kFourMinusPiOverPi * room * room;
  }
  x_pred_.noalias() = F_ * x_;
  P_pred_.noalias() = F_ * P_ * F_.transpose();
  P_pred_ += q * Q_unit_;
  x_ = x_pred_;
  P_ = P_pred_;
  o.valid = true;
  if (have) {
    const double nu = z - x_(0);
    const double S = P_(0, 0) + R_;
    const double nis = nu * nu / S;
    if (gate(nis, z, o) == Gate::kAccept) {
      const Vector3d p0 = P_.col(0);
      const Vector3d K = p0 / S;
      x_ += K * nu;
      // Joseph form (I - K H) P (I - K H)^T + K R K^T with H = e1, expanded: no 3x3 products
      // formed.
      P_ -= K * p0.transpose() + p0 * K.transpose();
      P_ += S * (K * K.transpose());
    }
  }
  o.x = x_(0);
  o.var = P_(0, 0);
  return o;
}

namespace {

// estimate_peak_acceleration on y, which it overwrites (jump points replaced): a caller whose
// series is its own copy saves another.
PeakAcceleration peak_acceleration_in_place(std::span<const double> t, std::vector<double>& y,
                                            double sigma) {
  const std::vector<double>& z = y;  // read as given until the jump points are known
  const size_t n = z.size();
  const double dt = std::max(median_interval(t), 1e-9);
  // Jump points would dominate any derivative: a sample over 4 sigma from its running median of 5
  // is flagged and replaced by the line between its nearest unflagged neighbours. (Not by the
  // median: on a steep slope a jump in the window shifts the median by a whole sample's step.)
  std::vector<char> bad(n, 0);
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(z[i])) {
      bad[i] = 1;
      continue;
    }
    if (i < 2 || i + 2 >= n) continue;
    std::array<double, 5> w{z[i - 2], z[i - 1], z[i], z[i + 1], z[i + 2]};
    if (!std::all_of(w.begin(), w.end(), [](double v) { return std::isfinite(v); })) continue;
    std::nth_element(w.begin(), w.begin() + 2, w.end());
    bad[i] = std::abs(z[i] - w[2]) > 4 * sigma;
  }
  // In place: a flagged sample is replaced from unflagged neighbours, which keep their values.
  for (size_t i = 0; i < n; ++i) {
    if (!bad[i]) continue;
    size_t lo = i, hi = i;
    while (lo > 0 && i - lo < 5 && bad[lo]) --lo;
    while (hi + 1 < n && hi - i < 5 && bad[hi]) ++hi;
    y[i] = bad[lo] || bad[hi] || lo == i || hi == i
               ? std::nan("")  // windows over it are skipped
               : z[lo] + (z[hi] - z[lo]) * (t[i] - t[lo]) / (t[hi] - t[lo]);
  }
  PeakAcceleration out;
  for (double window_s : {0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2}) {
    const auto m = static_cast<int>(std::lround(window_s / (2 * dt)));
    if (m < 2) continue;
    if (static_cast<size_t>(2 * m + 1) > n / 4) break;
    // Savitzky-Golay: the curvature of a least-squares parabola over 2m+1 samples, as weights.
    const double mean_j2 = (m + 1.0) * (2.0 * m + 1.0) * m / 3.0 / (2.0 * m + 1.0);
    double den = 0;
    for (int j = -m; j <= m; ++j) den += (j * j - mean_j2) * (j * j - mean_j2);
    std::vector<double> w(2 * m + 1);
    double w2 = 0;
    for (int j = -m; j <= m; ++j) {
      w[j + m] = 2 * (j * j - mean_j2) / den / (dt * dt);
      w2 += w[j + m] * w[j + m];
    }
    const double noise_p99 = 2.576 * sigma * std::sqrt(w2);  // |N(0, s)|'s 99th percentile
    std::vector<double> a;
    const size_t stride = static_cast<size_t>(std::max(1, m / 4));  // O(8n) per window
    a.reserve(n / stride + 1);
    for (size_t i = m; i + m < n; i += stride) {
      double acc = 0;
      for (int j = -m; j <= m; ++j) acc += w[j + m] * y[i + j];
      if (std::isfinite(acc)) a.push_back(std::abs(acc));
    }
    const double p99 = percentile_in_place(a, 0.99);
    // The shortest window keeps the peaks; it is used once its noise is a quarter of what it sees
    // (then noise adds ~3 %, removed in quadrature).
    if (p99 > 0 && noise_p99 <= 0.25 * p99) {
      out.p99 = std::sqrt(p99 * p99 - noise_p99 * noise_p99);
      out.window_s = 2 * m * dt;
      break;
    }
  }
  return out;
}

// estimate_params; with `own` (z's storage, the caller's to give up) without a copy of z.
FilterParams estimate_params_on(std::span<const double> t, std::span<const double> z,
                                FilterParams p, std::vector<std::string>* notes,
                                std::vector<double>* own) {
  check_series(t, z);
  char b[200];
  if (p.alpha_hz <= 0) {
    // current: 0.3/s, chosen on bench-like signals (docs/method.md); the others keep 1/s.
    p.alpha_hz = p.model == Model::kCurrent ? 0.3 : 1.0;
    if (notes)
      notes->push_back(p.model == Model::kCurrent
                           ? "alpha = 0.3 1/s (default maneuver frequency of the current model)"
                           : "alpha = 1.0 1/s (default maneuver frequency)");
  }
  if (p.sigma <= 0) {
    // Third differences cancel a smooth signal; white noise gives var = 20 sigma^2. MAD ignores
    // spikes.
    std::vector<double> d3;
    d3.reserve(z.size());
    for (size_t i = 3; i < z.size(); ++i) {
      const double d = z[i] - 3 * z[i - 1] + 3 * z[i - 2] - z[i - 3];
      if (std::isfinite(d)) d3.push_back(d);
    }
    const double med = median_in_place(d3);  // the order of d3 does not matter to the next median
    for (auto& v : d3) v = std::abs(v - med);
    p.sigma = std::max(1.4826 * median_in_place(d3) / std::sqrt(20.0), 1e-12);
    std::snprintf(b, sizeof b, "sigma = %.6g (estimated: robust third differences)", p.sigma);
    if (notes) notes->push_back(b);
  }
  if (p.a_max <= 0) {
    std::vector<double> copy;
    if (!own) copy.assign(z.begin(), z.end());
    const PeakAcceleration pk = peak_acceleration_in_place(t, own ? *own : copy, p.sigma);
    p.a_max = std::max(4.0 * pk.p99, 10 * p.sigma);
    if (pk.window_s > 0)
      std::snprintf(b, sizeof b,
                    "a_max = %.6g per s^2 (estimated: 4 x the 99th percentile %.4g of the second "
                    "derivative, fitted over %.2g s windows, noise removed)",
                    p.a_max, pk.p99, pk.window_s);
    else
      std::snprintf(b, sizeof b,
                    "a_max = %.6g per s^2 (no acceleration above the noise at any window up to "
                    "3.2 s: floor of 10 sigma)",
                    p.a_max);
    if (notes) notes->push_back(b);
  }
  return p;
}

}  // namespace

PeakAcceleration estimate_peak_acceleration(std::span<const double> t, std::span<const double> z,
                                            double sigma) {
  check_series(t, z);
  std::vector<double> y(z.begin(), z.end());
  return peak_acceleration_in_place(t, y, sigma);
}

FilterParams estimate_params(std::span<const double> t, std::span<const double> z, FilterParams p,
                             std::vector<std::string>* notes) {
  return estimate_params_on(t, z, p, notes, nullptr);
}

FilterParams estimate_params(std::span<const double> t, std::vector<double>&& z, FilterParams p,
                             std::vector<std::string>* notes) {
  return estimate_params_on(t, z, p, notes, &z);
}

FilterResult run_filter(const std::vector<double>& t, const std::vector<double>& z,
                        const FilterParams& params) {
  std::vector<std::string> notes;
  const FilterParams p = estimate_params(t, z, params, &notes);
  FilterResult r = forward(t, z, p, nullptr);
  r.notes = std::move(notes);
  return r;
}

FilterResult run_smoother(const std::vector<double>& t, const std::vector<double>& z,
                          const FilterParams& params) {
  std::vector<std::string> notes;
  FilterParams p = estimate_params(t, z, params, &notes);
  p.hold_mode = false;  // RTS over the single current model (the IMM has no plain RTS pass)
  std::vector<StepRecord> rec;
  rec.reserve(t.size());
  FilterResult r = forward(t, z, p, &rec);
  r.notes = std::move(notes);
  const size_t n = rec.size();
  if (n < 2) return r;
  Vector3d xs = rec[n - 1].x_post;
  Matrix3d Ps = rec[n - 1].P_post;
  for (size_t k = n - 1; k-- > 0;) {
    if (rec[k + 1].restart) {  // never smooth across a restart: segments are independent
      xs = rec[k].x_post;
      Ps = rec[k].P_post;
    } else {
      const Matrix3d& Pp = rec[k + 1].P_pred;
      const Matrix3d C = rec[k].P_post * rec[k + 1].F.transpose() *
                         Pp.completeOrthogonalDecomposition().pseudoInverse();
      xs = rec[k].x_post + C * (xs - rec[k + 1].x_pred);
      Ps = rec[k].P_post + C * (Ps - Pp) * C.transpose();
    }
    if (rec[k].valid) {
      r.x[k] = xs(0);
      r.var[k] = Ps(0, 0);
    }
  }
  return r;
}

}  // namespace hilbench::analysis
