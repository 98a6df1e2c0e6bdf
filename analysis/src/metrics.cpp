#include "hilbench/analysis/metrics.hpp"

#include <algorithm>
#include <cmath>

namespace hilbench::analysis {

ErrorStats error_stats(const std::vector<double>& est, const std::vector<double>& truth) {
  ErrorStats s;
  double sum_abs = 0, sum_sq = 0, sum_truth = 0;
  for (size_t i = 0; i < std::min(est.size(), truth.size()); ++i) {
    if (!std::isfinite(est[i]) || !std::isfinite(truth[i])) continue;
    const double e = std::abs(est[i] - truth[i]);
    sum_abs += e;
    sum_sq += e * e;
    sum_truth += std::abs(truth[i]);
    s.max_abs = std::max(s.max_abs, e);
    ++s.n;
  }
  if (!s.n) return s;
  const double n = static_cast<double>(s.n);
  s.mae = sum_abs / n;
  s.rms = std::sqrt(sum_sq / n);
  s.mae_pct = sum_truth > 0 ? 100.0 * sum_abs / sum_truth : 0;
  return s;
}

double estimate_delay_s(const std::vector<double>& sig, const std::vector<double>& ref, double dt_s,
                        double max_lag_s) {
  const size_t n = std::min(sig.size(), ref.size());
  if (n < 4 || dt_s <= 0) return 0;
  auto mean = [n](const std::vector<double>& v) {
    double s = 0;
    for (size_t i = 0; i < n; ++i) s += v[i];
    return s / static_cast<double>(n);
  };
  const double ms = mean(sig), mr = mean(ref);
  const int L = static_cast<int>(std::min<double>(max_lag_s / dt_s, static_cast<double>(n / 4)));
  auto corr = [&](int lag) {  // sig[i] ~ ref[i - lag]
    double c = 0;
    for (size_t i = 0; i < n; ++i) {
      const long j = static_cast<long>(i) - lag;
      if (j < 0 || j >= static_cast<long>(n)) continue;
      c += (sig[i] - ms) * (ref[static_cast<size_t>(j)] - mr);
    }
    return c;
  };
  int best = 0;
  double best_c = -1e300;
  for (int lag = -L; lag <= L; ++lag) {
    const double c = corr(lag);
    if (c > best_c) best_c = c, best = lag;
  }
  double frac = 0;
  if (best > -L && best < L) {
    const double cm = corr(best - 1), cp = corr(best + 1);
    const double den = cm - 2 * best_c + cp;
    if (den < 0) frac = 0.5 * (cm - cp) / den;
  }
  return (best + frac) * dt_s;
}

double least_squares_slope(const std::vector<double>& x, const std::vector<double>& y) {
  const size_t n = std::min(x.size(), y.size());
  double mx = 0, my = 0;
  for (size_t i = 0; i < n; ++i) mx += x[i], my += y[i];
  mx /= static_cast<double>(n), my /= static_cast<double>(n);
  double sxx = 0, sxy = 0;
  for (size_t i = 0; i < n; ++i) sxx += (x[i] - mx) * (x[i] - mx), sxy += (x[i] - mx) * (y[i] - my);
  return sxx > 0 ? sxy / sxx : std::nan("");
}

std::vector<double> interpolate(const std::vector<double>& tx, const std::vector<double>& vx,
                                const std::vector<double>& t) {
  std::vector<double> out(t.size(), std::nan(""));
  size_t j = 0;
  for (size_t i = 0; i < t.size(); ++i) {
    while (j + 1 < tx.size() && tx[j + 1] < t[i]) ++j;
    if (j + 1 < tx.size() && tx[j] <= t[i]) {
      const double w = (t[i] - tx[j]) / (tx[j + 1] - tx[j]);
      out[i] = vx[j] + w * (vx[j + 1] - vx[j]);
    }
  }
  return out;
}

std::vector<double> interpolate_hermite(const std::vector<double>& tx,
                                        const std::vector<double>& vx,
                                        const std::vector<double>& dvx,
                                        const std::vector<double>& t) {
  std::vector<double> out(t.size(), std::nan(""));
  size_t j = 0;
  for (size_t i = 0; i < t.size(); ++i) {
    while (j + 1 < tx.size() && tx[j + 1] < t[i]) ++j;
    if (!(j + 1 < tx.size() && tx[j] <= t[i])) continue;
    const double h = tx[j + 1] - tx[j], s = (t[i] - tx[j]) / h;
    const double y0 = vx[j], y1 = vx[j + 1], m0 = dvx[j], m1 = dvx[j + 1];
    const double chord = (y1 - y0) / h;
    if (!(std::abs(0.5 * (m0 + m1) - chord) <= 0.1 * std::abs(chord) + 1.0)) {
      out[i] = y0 + s * (y1 - y0);
      continue;
    }
    const double s2 = s * s, s3 = s2 * s;
    out[i] = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * m0 + (-2 * s3 + 3 * s2) * y1 +
             (s3 - s2) * h * m1;
  }
  return out;
}

std::vector<double> grid_sample_times(const std::vector<double>& t_rx, double rate_hz) {
  const size_t n = t_rx.size();
  std::vector<double> t(n);
  if (n == 0) return t;
  const double period = 1.0 / rate_hz;
  // Residual of each receipt against the grid; lost frames raise it for good, a late delivery only
  // for that sample. The suffix minimum keeps the first and drops the second.
  std::vector<double> r(n), suffix_min(n);
  for (size_t k = 0; k < n; ++k) r[k] = t_rx[k] - static_cast<double>(k) * period;
  suffix_min[n - 1] = r[n - 1];
  for (size_t k = n - 1; k-- > 0;) suffix_min[k] = std::min(r[k], suffix_min[k + 1]);
  size_t seg = 0;
  while (seg < n) {
    size_t end = seg + 1;
    while (end < n && suffix_min[end] - suffix_min[end - 1] <= 0.5 * period) ++end;
    double t0 = r[seg];
    for (size_t k = seg; k < end; ++k) t0 = std::min(t0, r[k]);
    for (size_t k = seg; k < end; ++k) t[k] = t0 + static_cast<double>(k) * period;
    seg = end;
  }
  return t;
}

}  // namespace hilbench::analysis
