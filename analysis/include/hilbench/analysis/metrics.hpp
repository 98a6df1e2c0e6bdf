#pragma once
// Error statistics of an estimate against truth. NaN pairs are skipped.
#include <cstddef>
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

/// Delay (seconds) of `sig` against `ref`, both on the uniform grid of step dt_s, by maximising
/// their cross-correlation over lags within +/- max_lag_s (parabolic peak interpolation).
double estimate_delay_s(const std::vector<double>& sig, const std::vector<double>& ref, double dt_s,
                        double max_lag_s);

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
std::vector<double> interpolate_hermite(const std::vector<double>& tx,
                                        const std::vector<double>& vx,
                                        const std::vector<double>& dvx,
                                        const std::vector<double>& t);

/// Sample times of a device that samples on its own clock at rate_hz, from the host's receipt
/// times: t_k = t0 + k / rate with t0 from the least-delayed sample (receipt carries link and
/// scheduling delay). A drop of the residual by over half a period means frames were lost: a new
/// segment starts.
std::vector<double> grid_sample_times(const std::vector<double>& t_rx_s, double rate_hz);

}  // namespace hilbench::analysis
