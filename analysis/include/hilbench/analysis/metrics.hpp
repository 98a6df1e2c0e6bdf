#pragma once
// Error statistics of an estimate against truth. NaN pairs are skipped.
#include <cstddef>
#include <functional>
#include <vector>

namespace hilbench::analysis {

struct ErrorStats {
  double mae_pct = 0;  // 100 * mean|est - truth| / mean|truth|: the paper's figure (section 4.3)
  double mae = 0;      // mean|est - truth|, signal unit
  double rms = 0;
  double max_abs = 0;
  size_t n = 0;
};

ErrorStats error_stats(const std::vector<double>& est, const std::vector<double>& truth);
/// error_stats a pair at a time (a series that is not held): the same sums in the same order.
class ErrorAccumulator {
 public:
  void add(double est, double truth);
  ErrorStats stats() const;

 private:
  double sum_abs_ = 0, sum_sq_ = 0, sum_truth_ = 0, max_abs_ = 0;
  size_t n_ = 0;
};

/// Delay (seconds) of `sig` against `ref`, both on the uniform grid of step dt_s, by maximising
/// their cross-correlation over lags within +/- max_lag_s (parabolic peak interpolation).
double estimate_delay_s(const std::vector<double>& sig, const std::vector<double>& ref, double dt_s,
                        double max_lag_s);
/// The same over n samples given a block at a time (fill(i0, i1, sig, ref) writes samples
/// [i0, i1) of both): two passes, the block and the lags' reach held, not the series.
using SeriesBlock = std::function<void(size_t i0, size_t i1, double* sig, double* ref)>;
double estimate_delay_s(size_t n, const SeriesBlock& fill, double dt_s, double max_lag_s);

/// Least-squares slope of y against x (centred sums); NaN for fewer than two distinct x.
double least_squares_slope(const std::vector<double>& x, const std::vector<double>& y);

/// Linear interpolation of (tx, vx) at times t (tx increasing); NaN outside [tx.front(),
/// tx.back()].
std::vector<double> interpolate(const std::vector<double>& tx, const std::vector<double>& vx,
                                const std::vector<double>& t);
/// Cubic Hermite interpolation of vx, whose derivative (per unit of tx) is dvx, at t; NaN outside
/// tx. A table polled at 25 Hz with its rates gives the angle between polls within 0.002 deg on a
/// 0.5 Hz 60 deg sine, where linear interpolation errs by 0.12 deg. An interval whose end rates
/// disagree with its chord (by more than 10 % and 1 unit/s: a rate read-back that lags, a stop) is
/// interpolated linearly.
/// One point of interpolate_hermite: t in [t0, t1], values y0, y1 and derivatives m0, m1 at the
/// ends (the same rule: linear where the end rates disagree with the chord).
double hermite_between(double t, double t0, double t1, double y0, double y1, double m0, double m1);
std::vector<double> interpolate_hermite(const std::vector<double>& tx,
                                        const std::vector<double>& vx,
                                        const std::vector<double>& dvx,
                                        const std::vector<double>& t);

/// Sample times of a device that samples on its own clock at rate_hz, from the host's receipt
/// times: t_k = t0 + k / rate with t0 from the least-delayed sample (receipt carries link and
/// scheduling delay). A rise of the residual by over half a period means frames were lost: a new
/// segment starts, if kConfirmLossS of samples follow it (a shorter tail is late, not lost).
inline constexpr double kConfirmLossS = 1.0;
std::vector<double> grid_sample_times(const std::vector<double>& t_rx_s, double rate_hz);
/// The same with receipt k given by t_rx_s(k) (the samples need not be copied into a vector).
std::vector<double> grid_sample_times(size_t n, const std::function<double(size_t)>& t_rx_s,
                                      double rate_hz);

}  // namespace hilbench::analysis
