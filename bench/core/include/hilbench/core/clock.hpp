#pragma once
// One clock shared by the simulators and the logger. In the lab it is the monotonic clock (scale
// 1); in simulation it runs `scale` times faster than the host's monotonic clock.
#include <chrono>
#include <cstdint>

namespace hilbench::core {

class SimClock {
 public:
  /// scale: simulated seconds per wall second (>= 1e-3). 1 = real time.
  explicit SimClock(double scale = 1.0);

  double scale() const { return scale_; }
  /// Simulated time since construction, nanoseconds.
  int64_t now_ns() const;
  /// Simulated time since construction, seconds.
  double now_s() const { return static_cast<double>(now_ns()) * 1e-9; }
  /// Blocks until simulated time reaches t_s (returns at once if it already has).
  void sleep_until_s(double t_s) const;
  /// Blocks for dt_s simulated seconds.
  void sleep_for_s(double dt_s) const;
  /// Wall-clock duration that spans dt_s simulated seconds.
  std::chrono::nanoseconds wall_for_s(double dt_s) const;

 private:
  std::chrono::steady_clock::time_point start_;
  double scale_;
};

}  // namespace hilbench::core
