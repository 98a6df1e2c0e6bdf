#pragma once
// Timestamps that are receipt times. A host that stamps each sample as it arrives over a USB serial
// adapter or a socket sees the link's bursts, not the sensor's clock: a USB latency timer or a
// polling reader hands over several samples at once (intervals of a few ms) and then nothing for
// a while. Filtered on those times, a kinematic filter predicts over the wrong intervals and its
// gap rule restarts it at every long pause. The sensor samples on its own steady clock, so the
// samples' true times are a grid: recovered from the sample count and the mean rate.
#include <span>
#include <string>
#include <vector>

namespace hilbench::analysis {

struct TimingReport {
  size_t n = 0;
  double median_interval_s = 0;  // of successive stamps
  double mean_interval_s = 0;    // the sensor's: median over windows of 64 samples
  double share_short = 0;        // intervals below half the mean
  double share_long = 0;         // intervals above 1.5 x the mean
  size_t non_increasing = 0;     // stamps not after the one before (equal or earlier)
  /// The stamps look like receipt times: the median interval below 0.6 x the mean (bursts), or
  /// stamps that do not increase. A sensor's own clock, jittered or with lost samples, is neither.
  bool bursty = false;
};
TimingReport inspect_timing(std::span<const double> t_s);

struct Regridded {
  std::vector<double> t_s;    // one per sample, strictly increasing
  double interval_s = 0;      // the grid's (the mean of its segments', by sample count)
  size_t segments = 0;        // stretches between real gaps, each a grid of its own
  double residual_rms_s = 0;  // stamp minus grid time: the link's timing noise
  std::string note;           // what was done, for the user
};
/// The samples on their sensor's grid: split at real gaps (an interval above gap_factor x the mean
/// interval), each stretch a line t = a + b * k fitted to its stamps by least squares (b = 1 /
/// rate_hz when rate_hz > 0: the device's known rate). Throws std::invalid_argument for fewer than
/// 3 samples or stamps that go back more than a gap.
Regridded regrid(std::span<const double> t_s, double rate_hz = 0, double gap_factor = 10);

}  // namespace hilbench::analysis
