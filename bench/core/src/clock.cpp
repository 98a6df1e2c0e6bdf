#include "hilbench/core/clock.hpp"

#include <algorithm>
#include <stdexcept>
#include <thread>

namespace hilbench::core {

SimClock::SimClock(double scale) : start_(std::chrono::steady_clock::now()), scale_(scale) {
  if (!(scale >= 1e-3)) throw std::invalid_argument("clock scale must be >= 0.001");
}

int64_t SimClock::now_ns() const {
  const auto wall = std::chrono::steady_clock::now() - start_;
  return static_cast<int64_t>(static_cast<double>(wall.count()) * scale_);
}

std::chrono::nanoseconds SimClock::wall_for_s(double dt_s) const {
  return std::chrono::nanoseconds(static_cast<int64_t>(std::max(0.0, dt_s) * 1e9 / scale_));
}

void SimClock::sleep_until_s(double t_s) const {
  const auto wall_target =
      start_ + std::chrono::nanoseconds(static_cast<int64_t>(std::max(0.0, t_s) * 1e9 / scale_));
  std::this_thread::sleep_until(wall_target);
}

void SimClock::sleep_for_s(double dt_s) const {
  std::this_thread::sleep_for(wall_for_s(dt_s));
}

}  // namespace hilbench::core
