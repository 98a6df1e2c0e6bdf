#include "hilbench/analysis/timing.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace hilbench::analysis {

namespace {

// Samples a window spans: enough bursts of a link (up to ~16 samples each) that the window's
// duration is the sensor's, not the link's.
size_t window_of(size_t n) {
  return std::clamp<size_t>(n / 4, 1, 64);
}

// The sensor's interval: the median, over windows of `window_of` samples, of a window's duration
// per sample. A link's bursts average out inside a window; a real gap spoils only the few windows
// that hold it.
double windowed_interval(std::span<const double> t) {
  const size_t w = window_of(t.size());
  std::vector<double> v;
  v.reserve(t.size() - w);
  for (size_t i = 0; i + w < t.size(); ++i) v.push_back((t[i + w] - t[i]) / static_cast<double>(w));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace

TimingReport inspect_timing(std::span<const double> t) {
  TimingReport r;
  r.n = t.size();
  if (t.size() < 3) return r;
  std::vector<double> d;
  d.reserve(t.size());
  for (size_t i = 1; i < t.size(); ++i) d.push_back(t[i] - t[i - 1]);
  r.mean_interval_s = windowed_interval(t);
  size_t shorter = 0, longer = 0;
  for (double x : d) {
    r.non_increasing += !(x > 0);
    shorter += x < 0.5 * r.mean_interval_s;
    longer += x > 1.5 * r.mean_interval_s;
  }
  r.share_short = static_cast<double>(shorter) / static_cast<double>(d.size());
  r.share_long = static_cast<double>(longer) / static_cast<double>(d.size());
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  r.median_interval_s = d[d.size() / 2];
  // A steady clock, jittered or missing samples, has its median near its mean (a lost sample makes
  // one long interval, not many short ones); a bursty link has most intervals short.
  r.bursty = r.non_increasing > 0 || r.median_interval_s < 0.6 * r.mean_interval_s;
  return r;
}

Regridded regrid(std::span<const double> t, double rate_hz, double gap_factor) {
  const size_t n = t.size();
  if (n < 3) throw std::invalid_argument("regrid: fewer than 3 samples");
  for (size_t i = 1; i < n; ++i)
    if (!std::isfinite(t[i]) || !std::isfinite(t[i - 1]))
      throw std::invalid_argument("regrid: a stamp is not a number (sample " +
                                  std::to_string(i + 1) + ")");
  const double fitted_s = windowed_interval(t);
  const double nominal_s = rate_hz > 0 ? 1.0 / rate_hz : fitted_s;
  if (!(nominal_s > 0)) throw std::invalid_argument("regrid: the stamps do not advance");
  const double gap_s = gap_factor * nominal_s;
  // A stamp is its sample's time plus the link's delay (never negative, bounded): t_i - i T keeps
  // to a band whose floor is the sensor's clock. A real gap (samples lost, the sensor or the link
  // stopped) lifts the floor for good; a burst's pause does not, the burst after it catching up.
  const size_t w = window_of(n);
  std::vector<double> lag(n);
  for (size_t i = 0; i < n; ++i) lag[i] = t[i] - nominal_s * static_cast<double>(i);
  std::vector<size_t> starts{0};
  for (size_t i = 1; i < n; ++i) {
    if (t[i] - t[i - 1] < -gap_s)
      throw std::invalid_argument("regrid: a stamp goes back " + std::to_string(t[i - 1] - t[i]) +
                                  " s (sample " + std::to_string(i + 1) + ")");
    if (t[i] - t[i - 1] <= gap_s || i < starts.back() + 1) continue;
    const double before =
        *std::min_element(lag.begin() + static_cast<std::ptrdiff_t>(i > w ? i - w : 0),
                          lag.begin() + static_cast<std::ptrdiff_t>(i));
    const double after =
        *std::min_element(lag.begin() + static_cast<std::ptrdiff_t>(i),
                          lag.begin() + static_cast<std::ptrdiff_t>(std::min(n, i + w)));
    if (after - before > gap_s) starts.push_back(i);
  }
  starts.push_back(n);
  Regridded g;
  g.t_s.resize(n);
  double weighted = 0, sq = 0;
  for (size_t s = 0; s + 1 < starts.size(); ++s) {
    const size_t begin = starts[s], m = starts[s + 1] - begin;
    // The stretch's own rate when it is long enough to say (a crystal is not exactly nominal).
    double b = nominal_s;
    if (rate_hz <= 0 && m >= 200) {
      double sk = 0, st = 0, skk = 0, skt = 0;
      for (size_t k = 0; k < m; ++k) {
        const double kk = static_cast<double>(k);
        sk += kk, st += t[begin + k], skk += kk * kk, skt += kk * t[begin + k];
      }
      const double mm = static_cast<double>(m);
      const double den = mm * skk - sk * sk;
      if (den > 0) b = (mm * skt - sk * st) / den;
      if (!(b > 0)) b = nominal_s;
    }
    // Anchored on the floor: no sample is received before it was taken.
    double a = INFINITY;
    for (size_t k = 0; k < m; ++k) a = std::min(a, t[begin + k] - b * static_cast<double>(k));
    if (begin > 0) a = std::max(a, g.t_s[begin - 1] + 0.5 * b);
    for (size_t k = 0; k < m; ++k) {
      g.t_s[begin + k] = a + b * static_cast<double>(k);
      sq += std::pow(t[begin + k] - g.t_s[begin + k], 2);
    }
    weighted += b * static_cast<double>(m);
    ++g.segments;
  }
  g.interval_s = weighted / static_cast<double>(n);
  g.residual_rms_s = std::sqrt(sq / static_cast<double>(n));
  char b[240];
  std::snprintf(b, sizeof b,
                "on the sensor's grid: %.6g Hz (%s), %zu stretch%s split at gaps over %.3g ms; the "
                "stamps lag it by %.3g ms RMS",
                1.0 / g.interval_s, rate_hz > 0 ? "given" : "fitted to the stamps", g.segments,
                g.segments == 1 ? "" : "es", 1e3 * gap_s, 1e3 * g.residual_rms_s);
  g.note = b;
  if (rate_hz > 0 && std::abs(fitted_s * rate_hz - 1) > 0.01) {
    std::snprintf(b, sizeof b,
                  "; the stamps' interval is %.4g ms, not 1/%.6g Hz: samples were lost or the "
                  "rate is another, and the grid drifts from the truth",
                  1e3 * fitted_s, rate_hz);
    g.note += b;
  }
  return g;
}

}  // namespace hilbench::analysis
