#include "hilbench/turntable/axis.hpp"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>

namespace hilbench::turntable {

using regs::AxisMode;
using regs::Command;
using regs::FaultCode;

namespace {
constexpr double kStepS = 1e-3;
constexpr double kTwoPi = 6.283185307179586;
// Servo settling after a move: a damped oscillation that starts with the arrival rate (so position
// and rate stay continuous) and is cut off, in position, after kSettleS.
constexpr double kSettleOmega = 2 * 3.141592653589793 * 25.0;  // rad/s
constexpr double kSettleTau = 0.015;                           // s
constexpr double kSettleS = 0.08;
// A commanded axis that does not move for this long latches a following error.
constexpr double kFollowingErrorS = 0.5;
// Gain of the tracking loop that follows a sine reference (1/s): settles in a few 1/kp.
constexpr double kTrackGain = 25.0;

__attribute__((format(printf, 1, 2))) std::string fmt(const char* f, ...) {
  char buf[200];
  va_list ap;
  va_start(ap, f);
  std::vsnprintf(buf, sizeof buf, f, ap);
  va_end(ap);
  return buf;
}

std::optional<LimitViolation> violation(FaultCode code, int axis, const std::string& what) {
  const char* name = (axis >= 0 && axis < regs::kAxes) ? kAxisNames[axis] : "axis";
  return LimitViolation{code, std::string(name) + ": " + what};
}
}  // namespace

const char* regs::fault_name(FaultCode code) {
  switch (code) {
    case FaultCode::kNone:
      return "none";
    case FaultCode::kPositionLimit:
      return "position limit";
    case FaultCode::kRateLimit:
      return "rate limit";
    case FaultCode::kAccelLimit:
      return "acceleration limit";
    case FaultCode::kWatchdog:
      return "watchdog timeout";
    case FaultCode::kEmergencyStop:
      return "emergency stop";
    case FaultCode::kFollowingError:
      return "following error (axis stuck)";
    case FaultCode::kNotEnabled:
      return "axis not enabled";
    case FaultCode::kDriveError:
      return "drive error";
  }
  return "unknown fault";
}

const char* regs::mode_name(AxisMode mode) {
  switch (mode) {
    case AxisMode::kIdle:
      return "idle";
    case AxisMode::kPosition:
      return "position";
    case AxisMode::kRate:
      return "rate";
    case AxisMode::kSine:
      return "sine";
    case AxisMode::kHoming:
      return "homing";
    case AxisMode::kStopping:
      return "stopping";
  }
  return "unknown";
}

std::optional<LimitViolation> check_command(const AxisLimits& lim, int axis,
                                            const AxisCommand& cmd) {
  auto in_window = [&](double p) {
    return lim.continuous || (p >= lim.min_deg - 1e-9 && p <= lim.max_deg + 1e-9);
  };
  auto check_accel = [&](double a) -> std::optional<LimitViolation> {
    if (!(a > 0))
      return violation(FaultCode::kAccelLimit, axis,
                       fmt("acceleration %.3f deg/s^2 must be > 0", a));
    if (a > lim.max_accel_dps2 + 1e-9)
      return violation(
          FaultCode::kAccelLimit, axis,
          fmt("acceleration %.3f deg/s^2 exceeds the limit %.3f deg/s^2", a, lim.max_accel_dps2));
    return std::nullopt;
  };
  switch (cmd.command) {
    case Command::kMove: {
      if (!in_window(cmd.target_deg))
        return violation(FaultCode::kPositionLimit, axis,
                         fmt("target %.3f deg is outside the window [%.3f, %.3f] deg",
                             cmd.target_deg, lim.min_deg, lim.max_deg));
      if (!(cmd.rate_dps > 0) || cmd.rate_dps > lim.max_rate_dps + 1e-9)
        return violation(
            FaultCode::kRateLimit, axis,
            fmt("rate %.3f deg/s is outside (0, %.3f] deg/s", cmd.rate_dps, lim.max_rate_dps));
      return check_accel(cmd.accel_dps2);
    }
    case Command::kRate: {
      if (std::abs(cmd.rate_dps) > lim.max_rate_dps + 1e-9)
        return violation(
            FaultCode::kRateLimit, axis,
            fmt("rate %.3f deg/s exceeds the limit %.3f deg/s", cmd.rate_dps, lim.max_rate_dps));
      if (!lim.continuous && cmd.rate_dps != 0)
        return violation(FaultCode::kPositionLimit, axis,
                         "rate mode needs a continuous (slip-ring) axis");
      return check_accel(cmd.accel_dps2);
    }
    case Command::kSine: {
      const double w = kTwoPi * cmd.frequency_hz;
      if (!(cmd.frequency_hz > 0) || !(cmd.amplitude_deg >= 0))
        return violation(FaultCode::kRateLimit, axis,
                         fmt("sine needs frequency > 0 and amplitude >= 0 (got %.3f Hz, %.3f deg)",
                             cmd.frequency_hz, cmd.amplitude_deg));
      if (!in_window(cmd.target_deg - cmd.amplitude_deg) ||
          !in_window(cmd.target_deg + cmd.amplitude_deg))
        return violation(FaultCode::kPositionLimit, axis,
                         fmt("sine swing %.3f +/- %.3f deg leaves the window [%.3f, %.3f] deg",
                             cmd.target_deg, cmd.amplitude_deg, lim.min_deg, lim.max_deg));
      if (w * cmd.amplitude_deg > lim.max_rate_dps + 1e-9)
        return violation(FaultCode::kRateLimit, axis,
                         fmt("sine peak rate %.3f deg/s exceeds the limit %.3f deg/s",
                             w * cmd.amplitude_deg, lim.max_rate_dps));
      if (w * w * cmd.amplitude_deg > lim.max_accel_dps2 + 1e-9)
        return violation(FaultCode::kAccelLimit, axis,
                         fmt("sine peak acceleration %.3f deg/s^2 exceeds the limit %.3f deg/s^2",
                             w * w * cmd.amplitude_deg, lim.max_accel_dps2));
      return std::nullopt;
    }
    case Command::kStop:
      if (cmd.accel_dps2 != 0) return check_accel(cmd.accel_dps2);
      return std::nullopt;
    default:
      return std::nullopt;
  }
}

uint16_t AxisDynamics::status_bits() const {
  uint16_t s = 0;
  if (enabled_) s |= regs::kStEnabled;
  if (rate_dps_ != 0 || (mode_ != AxisMode::kIdle)) s |= regs::kStMoving;
  if (mode_ == AxisMode::kIdle && std::abs(pos_deg_ - target_deg_) < 1e-3) s |= regs::kStInPosition;
  if (fault_ != FaultCode::kNone) s |= regs::kStFault;
  if (homed_) s |= regs::kStHomed;
  return s;
}

std::optional<LimitViolation> AxisDynamics::apply(const AxisCommand& cmd, double t_s, int axis) {
  advance(t_s);
  switch (cmd.command) {
    case Command::kNone:
      return std::nullopt;
    case Command::kEnable:
      enabled_ = true;
      return std::nullopt;
    case Command::kDisable:
      start_stop(limits_.max_accel_dps2);
      enabled_ = false;
      return std::nullopt;
    case Command::kFaultReset:
      if (rate_dps_ == 0) fault_ = FaultCode::kNone;
      return std::nullopt;
    case Command::kEmergencyStop:
      start_stop(limits_.max_accel_dps2);
      fault_ = FaultCode::kEmergencyStop;
      return std::nullopt;
    case Command::kStop:
      if (auto v = check_command(limits_, axis, cmd)) return v;
      start_stop(cmd.accel_dps2 > 0 ? cmd.accel_dps2 : limits_.max_accel_dps2);
      return std::nullopt;
    default:
      break;
  }
  // Motion commands: refused while faulted or disabled, and when beyond the limits.
  if (fault_ != FaultCode::kNone)
    return violation(fault_, axis,
                     std::string("fault latched (") + regs::fault_name(fault_) +
                         "): reset it before commanding motion");
  if (!enabled_) return violation(FaultCode::kNotEnabled, axis, "axis is disabled");
  AxisCommand c = cmd;
  if (c.command == Command::kHome) {
    c.command = Command::kMove;
    c.target_deg = 0;
    c.rate_dps = limits_.max_rate_dps / 2;
    c.accel_dps2 = limits_.max_accel_dps2 / 2;
  }
  if (auto v = check_command(limits_, axis, c)) return v;
  cmd_accel_dps2_ = c.accel_dps2;
  settling_ = false;
  stuck_s_ = 0;
  switch (c.command) {
    case Command::kMove:
      target_deg_ = c.target_deg;
      cmd_rate_dps_ = c.rate_dps;
      mode_ = cmd.command == Command::kHome ? AxisMode::kHoming : AxisMode::kPosition;
      break;
    case Command::kRate:
      cmd_rate_dps_ = c.rate_dps;
      mode_ = AxisMode::kRate;
      break;
    case Command::kSine:
      target_deg_ = c.target_deg;
      sine_amp_deg_ = c.amplitude_deg;
      sine_freq_hz_ = c.frequency_hz;
      sine_phase_deg_ = c.phase_deg;
      sine_t0_s_ = t_s_;
      mode_ = AxisMode::kSine;
      break;
    default:
      break;
  }
  return std::nullopt;
}

void AxisDynamics::start_stop(double decel_dps2) {
  cmd_accel_dps2_ = decel_dps2;
  if (settling_) rate_dps_ = 0;
  settling_ = false;
  mode_ = (rate_dps_ == 0) ? AxisMode::kIdle : AxisMode::kStopping;
  if (mode_ == AxisMode::kIdle) target_deg_ = pos_deg_;
}

void AxisDynamics::fault_stop(FaultCode code) {
  fault_ = code;
  start_stop(limits_.max_accel_dps2);
}

void AxisDynamics::advance(double t_s) {
  while (t_s_ + kStepS <= t_s) {
    step(kStepS);
    t_s_ += kStepS;
  }
}

void AxisDynamics::step(double dt) {
  if (stuck_) {
    rate_dps_ = 0;
    if (mode_ == AxisMode::kIdle || mode_ == AxisMode::kStopping) {
      mode_ = AxisMode::kIdle;
      stuck_s_ = 0;
    } else if ((stuck_s_ += dt) > kFollowingErrorS) {
      fault_stop(FaultCode::kFollowingError);
    }
    return;
  }
  if (settling_) {
    settle_s_ += dt;
    if (settle_s_ >= kSettleS) {
      settling_ = false;
      pos_deg_ = target_deg_;
      rate_dps_ = 0;
      if (mode_ == AxisMode::kHoming) homed_ = true;
      mode_ = AxisMode::kIdle;
      return;
    }
    const double env = std::exp(-settle_s_ / kSettleTau);
    const double e = settle_v0_ / kSettleOmega * env * std::sin(kSettleOmega * settle_s_);
    const double prev = pos_deg_;
    pos_deg_ = target_deg_ + e;
    rate_dps_ = (pos_deg_ - prev) / dt;
    return;
  }
  const double a = std::min(cmd_accel_dps2_ > 0 ? cmd_accel_dps2_ : limits_.max_accel_dps2,
                            limits_.max_accel_dps2);
  double v_des = 0;
  switch (mode_) {
    case AxisMode::kIdle:
      rate_dps_ = 0;
      return;
    case AxisMode::kStopping:
      v_des = 0;
      break;
    case AxisMode::kRate:
      v_des = cmd_rate_dps_;
      break;
    case AxisMode::kPosition:
    case AxisMode::kHoming: {
      const double d = target_deg_ - pos_deg_;
      if (std::abs(d) <= 2 * a * dt * dt && std::abs(rate_dps_) <= 2.5 * a * dt) {
        pos_deg_ = target_deg_;
        settling_ = true;
        settle_s_ = 0;
        settle_v0_ = rate_dps_;
        return;
      }
      // Time-optimal approach: the fastest rate from which the axis can still stop at the target.
      v_des = std::copysign(std::min(cmd_rate_dps_, std::sqrt(2 * a * std::abs(d))), d);
      break;
    }
    case AxisMode::kSine: {
      const double w = kTwoPi * sine_freq_hz_;
      const double tau = t_s_ + dt - sine_t0_s_;
      const double ph = w * tau + sine_phase_deg_ * kTwoPi / 360.0;
      // The amplitude ramps in over the first period, as a table starts a sinusoid: started at full
      // amplitude from rest, the rate- and acceleration-limited loop overshoots and (near the
      // acceleration limit) settles into a larger limit cycle.
      const double ramp_s = 1.0 / sine_freq_hz_;
      const double env = std::min(1.0, tau / ramp_s);
      const double denv = tau < ramp_s ? 1.0 / ramp_s : 0.0;
      const double ref = target_deg_ + sine_amp_deg_ * env * std::sin(ph);
      const double ref_rate = sine_amp_deg_ * (env * w * std::cos(ph) + denv * std::sin(ph));
      v_des = ref_rate + kTrackGain * (ref - pos_deg_);
      break;
    }
  }
  v_des = std::clamp(v_des, -limits_.max_rate_dps, limits_.max_rate_dps);
  const double dv = std::clamp(v_des - rate_dps_, -a * dt, a * dt);
  rate_dps_ += dv;
  pos_deg_ += rate_dps_ * dt;
  if (!limits_.continuous && (pos_deg_ < limits_.min_deg || pos_deg_ > limits_.max_deg)) {
    pos_deg_ = std::clamp(pos_deg_, limits_.min_deg, limits_.max_deg);
    rate_dps_ = 0;
    fault_ = FaultCode::kPositionLimit;
    mode_ = AxisMode::kIdle;
    target_deg_ = pos_deg_;
  }
  if (mode_ == AxisMode::kStopping && rate_dps_ == 0) {
    mode_ = AxisMode::kIdle;
    target_deg_ = pos_deg_;
  }
}

}  // namespace hilbench::turntable
