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

}  // namespace hilbench::analysis
