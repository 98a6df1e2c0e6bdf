#include "hilbench/analysis/metrics.hpp"

#include <algorithm>
#include <cmath>

namespace hilbench::analysis {

void ErrorAccumulator::add(double est, double truth) {
  if (!std::isfinite(est) || !std::isfinite(truth)) return;
  const double e = std::abs(est - truth);
  sum_abs_ += e;
  sum_sq_ += e * e;
  sum_truth_ += std::abs(truth);
  max_abs_ = std::max(max_abs_, e);
  ++n_;
}

ErrorStats ErrorAccumulator::stats() const {
  ErrorStats s;
  s.n = n_;
  s.max_abs = max_abs_;
  if (!n_) return s;
  const double n = static_cast<double>(n_);
  s.mae = sum_abs_ / n;
  s.rms = std::sqrt(sum_sq_ / n);
  s.mae_pct = sum_truth_ > 0 ? 100.0 * sum_abs_ / sum_truth_ : 0;
  return s;
}

ErrorStats error_stats(const std::vector<double>& est, const std::vector<double>& truth) {
  ErrorAccumulator acc;
  for (size_t i = 0; i < std::min(est.size(), truth.size()); ++i) acc.add(est[i], truth[i]);
  return acc.stats();
}

double estimate_delay_s(const std::vector<double>& sig, const std::vector<double>& ref, double dt_s,
                        double max_lag_s) {
  const size_t n = std::min(sig.size(), ref.size());
  return estimate_delay_s(
      n,
      [&](size_t i0, size_t i1, double* s, double* r) {
        std::copy(sig.begin() + static_cast<long>(i0), sig.begin() + static_cast<long>(i1), s);
        std::copy(ref.begin() + static_cast<long>(i0), ref.begin() + static_cast<long>(i1), r);
      },
      dt_s, max_lag_s);
}

double estimate_delay_s(size_t n, const SeriesBlock& fill, double dt_s, double max_lag_s) {
  if (n < 4 || dt_s <= 0) return 0;
  constexpr size_t kBlock = 1 << 16;
  std::vector<double> sig, ref;
  double ms = 0, mr = 0;  // the means, summed in sample order
  for (size_t i0 = 0; i0 < n; i0 += kBlock) {
    const size_t i1 = std::min(n, i0 + kBlock);
    sig.resize(i1 - i0), ref.resize(i1 - i0);
    fill(i0, i1, sig.data(), ref.data());
    for (double v : sig) ms += v;
    for (double v : ref) mr += v;
  }
  ms /= static_cast<double>(n), mr /= static_cast<double>(n);
  const int L = static_cast<int>(std::min<double>(max_lag_s / dt_s, static_cast<double>(n / 4)));
  // c[lag] = sum over i of (sig[i] - ms) (ref[i - lag] - mr), each sum in sample order: a block of
  // sig with the reference it meets, L samples either side.
  std::vector<double> c(static_cast<size_t>(2 * L + 1), 0.0);
  const size_t Lz = static_cast<size_t>(L);
  for (size_t i0 = 0; i0 < n; i0 += kBlock) {
    const size_t i1 = std::min(n, i0 + kBlock);
    const size_t r0 = i0 >= Lz ? i0 - Lz : 0, r1 = std::min(n, i1 + Lz);
    sig.resize(r1 - r0), ref.resize(r1 - r0);
    fill(r0, r1, sig.data(), ref.data());
    for (size_t i = i0; i < i1; ++i) {
      const double si = sig[i - r0] - ms;
      for (int lag = -L; lag <= L; ++lag) {
        const long j = static_cast<long>(i) - lag;
        if (j < 0 || j >= static_cast<long>(n)) continue;
        c[static_cast<size_t>(lag + L)] += si * (ref[static_cast<size_t>(j) - r0] - mr);
      }
    }
  }
  int best = 0;
  double best_c = -1e300;
  for (int lag = -L; lag <= L; ++lag)
    if (c[static_cast<size_t>(lag + L)] > best_c)
      best_c = c[static_cast<size_t>(lag + L)], best = lag;
  double frac = 0;
  if (best > -L && best < L) {
    const double cm = c[static_cast<size_t>(best - 1 + L)],
                 cp = c[static_cast<size_t>(best + 1 + L)];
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
    out[i] = hermite_between(t[i], tx[j], tx[j + 1], vx[j], vx[j + 1], dvx[j], dvx[j + 1]);
  }
  return out;
}

double hermite_between(double t, double t0, double t1, double y0, double y1, double m0, double m1) {
  const double h = t1 - t0, s = (t - t0) / h;
  const double chord = (y1 - y0) / h;
  if (!(std::abs(0.5 * (m0 + m1) - chord) <= 0.1 * std::abs(chord) + 1.0))
    return y0 + s * (y1 - y0);
  const double s2 = s * s, s3 = s2 * s;
  return (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * m0 + (-2 * s3 + 3 * s2) * y1 +
         (s3 - s2) * h * m1;
}

std::vector<double> grid_sample_times(const std::vector<double>& t_rx, double rate_hz) {
  return grid_sample_times(
      t_rx.size(), [&](size_t k) { return t_rx[k]; }, rate_hz);
}

std::vector<double> grid_sample_times(size_t n, const std::function<double(size_t)>& t_rx,
                                      double rate_hz) {
  std::vector<double> t(n);
  if (n == 0) return t;
  const double period = 1.0 / rate_hz;
  // Residual of each receipt against the grid; lost frames raise it for good, a late delivery only
  // for that sample. The suffix minimum keeps the first and drops the second.
  auto r = [&](size_t k) { return t_rx(k) - static_cast<double>(k) * period; };
  // The suffix minima are kept in t itself (a long run's memory): a segment's times overwrite
  // only minima that no later segment reads.
  std::vector<double>& suffix_min = t;
  suffix_min[n - 1] = r(n - 1);
  for (size_t k = n - 1; k-- > 0;) suffix_min[k] = std::min(r(k), suffix_min[k + 1]);
  // A rise with fewer than a second of samples after it is the tail of the run read late (a host
  // held up at the end delivers its last frames in one read): nothing after it shows that the
  // grid moved, so it is not taken as frames lost.
  const size_t confirm =
      std::max<size_t>(4, static_cast<size_t>(std::ceil(rate_hz * kConfirmLossS)));
  size_t seg = 0;
  while (seg < n) {
    size_t end = seg + 1;
    while (end < n && (suffix_min[end] - suffix_min[end - 1] <= 0.5 * period || n - end < confirm))
      ++end;
    double t0 = r(seg);
    for (size_t k = seg; k < end; ++k) t0 = std::min(t0, r(k));
    for (size_t k = seg; k < end; ++k) t[k] = t0 + static_cast<double>(k) * period;
    seg = end;
  }
  return t;
}

}  // namespace hilbench::analysis
