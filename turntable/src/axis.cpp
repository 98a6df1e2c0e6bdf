#include "hilbench/turntable/axis.hpp"
#include "hilbench/core/lookup.hpp"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>

namespace hilbench::turntable {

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

std::optional<LimitViolation> violation(Fault code, int axis, const std::string& what) {
  const char* name = (axis >= 0 && axis < kAxes) ? kAxisNames[axis] : "axis";
  return LimitViolation{code, std::string(name) + ": " + what};
}
}  // namespace

constexpr const char* const kCommandNames[] = {"none",    "move",           "rate", "sine",
                                               "stop",    "emergency stop", "home", "enable",
                                               "disable", "fault reset"};
static_assert(std::size(kCommandNames) == static_cast<size_t>(Command::kFaultReset) + 1,
              "one entry per enumerator");

const char* command_name(Command c) {
  return core::at(kCommandNames, c, "unknown command");
}

constexpr const char* const kFaultNames[] = {"none",
                                             "position limit",
                                             "rate limit",
                                             "acceleration limit",
                                             "watchdog timeout",
                                             "emergency stop",
                                             "following error (axis stuck)",
                                             "axis not enabled",
                                             "drive error"};
static_assert(std::size(kFaultNames) == static_cast<size_t>(Fault::kDriveError) + 1,
              "one entry per enumerator");

const char* fault_name(Fault code) {
  return core::at(kFaultNames, code, "unknown fault");
}

constexpr const char* const kModeNames[] = {"idle", "position", "rate",
                                            "sine", "homing",   "stopping"};
static_assert(std::size(kModeNames) == static_cast<size_t>(Mode::kStopping) + 1,
              "one entry per enumerator");

const char* mode_name(Mode mode) {
  return core::at(kModeNames, mode, "unknown");
}

std::optional<LimitViolation> check_command(const AxisLimits& lim, int axis,
                                            const AxisCommand& cmd) {
  auto in_window = [&](double p) {
    return lim.continuous || (p >= lim.min_deg - 1e-9 && p <= lim.max_deg + 1e-9);
  };
  auto check_accel = [&](double a) -> std::optional<LimitViolation> {
    if (!(a > 0))
      return violation(Fault::kAccelLimit, axis, fmt("acceleration %.3f deg/s^2 must be > 0", a));
    if (a > lim.max_accel_dps2 + 1e-9)
      return violation(
          Fault::kAccelLimit, axis,
          fmt("acceleration %.3f deg/s^2 exceeds the limit %.3f deg/s^2", a, lim.max_accel_dps2));
    return std::nullopt;
  };
  switch (cmd.command) {
    case Command::kMove: {
      if (!in_window(cmd.target_deg))
        return violation(Fault::kPositionLimit, axis,
                         fmt("target %.3f deg is outside the window [%.3f, %.3f] deg",
                             cmd.target_deg, lim.min_deg, lim.max_deg));
      if (!(cmd.rate_dps > 0) || cmd.rate_dps > lim.max_rate_dps + 1e-9)
        return violation(
            Fault::kRateLimit, axis,
            fmt("rate %.3f deg/s is outside (0, %.3f] deg/s", cmd.rate_dps, lim.max_rate_dps));
      return check_accel(cmd.accel_dps2);
    }
    case Command::kRate: {
      if (std::abs(cmd.rate_dps) > lim.max_rate_dps + 1e-9)
        return violation(
            Fault::kRateLimit, axis,
            fmt("rate %.3f deg/s exceeds the limit %.3f deg/s", cmd.rate_dps, lim.max_rate_dps));
      if (!lim.continuous && cmd.rate_dps != 0)
        return violation(Fault::kPositionLimit, axis,
                         "rate mode needs a continuous (slip-ring) axis");
      return check_accel(cmd.accel_dps2);
    }
    case Command::kSine: {
      const double w = kTwoPi * cmd.frequency_hz;
      if (!(cmd.frequency_hz > 0) || !(cmd.amplitude_deg >= 0))
        return violation(Fault::kRateLimit, axis,
                         fmt("sine needs frequency > 0 and amplitude >= 0 (got %.3f Hz, %.3f deg)",
                             cmd.frequency_hz, cmd.amplitude_deg));
      if (!in_window(cmd.target_deg - cmd.amplitude_deg) ||
          !in_window(cmd.target_deg + cmd.amplitude_deg))
        return violation(Fault::kPositionLimit, axis,
                         fmt("sine swing %.3f +/- %.3f deg leaves the window [%.3f, %.3f] deg",
                             cmd.target_deg, cmd.amplitude_deg, lim.min_deg, lim.max_deg));
      if (w * cmd.amplitude_deg > lim.max_rate_dps + 1e-9)
        return violation(Fault::kRateLimit, axis,
                         fmt("sine peak rate %.3f deg/s exceeds the limit %.3f deg/s",
                             w * cmd.amplitude_deg, lim.max_rate_dps));
      if (w * w * cmd.amplitude_deg > lim.max_accel_dps2 + 1e-9)
        return violation(Fault::kAccelLimit, axis,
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

AxisFlags AxisDynamics::flags() const {
  AxisFlags f;
  f.enabled = enabled_;
  f.moving = rate_dps_ != 0 || mode_ != Mode::kIdle;
  f.in_position = mode_ == Mode::kIdle && std::abs(pos_deg_ - target_deg_) < 1e-3;
  f.fault = fault_ != Fault::kNone;
  f.homed = homed_;
  return f;
}

namespace regs {

// The Modbus map's numbers for the model's words (REGISTERS.md); nothing else knows them.
namespace {
constexpr std::array<Command, 10> kCommands = {
    Command::kNone,    Command::kMove,          Command::kRate, Command::kSine,
    Command::kStop,    Command::kEmergencyStop, Command::kHome, Command::kEnable,
    Command::kDisable, Command::kFaultReset};
constexpr std::array<Mode, 6> kModes = {Mode::kIdle, Mode::kPosition, Mode::kRate,
                                        Mode::kSine, Mode::kHoming,   Mode::kStopping};
constexpr std::array<Fault, 9> kFaults = {
    Fault::kNone,           Fault::kPositionLimit, Fault::kRateLimit,
    Fault::kAccelLimit,     Fault::kWatchdog,      Fault::kEmergencyStop,
    Fault::kFollowingError, Fault::kNotEnabled,    Fault::kDriveError};
template <typename T, size_t N>
uint16_t index_of(const std::array<T, N>& table, T v) {
  return static_cast<uint16_t>(std::find(table.begin(), table.end(), v) - table.begin());
}
}  // namespace

uint16_t encode(Command c) {
  return index_of(kCommands, c);
}
uint16_t encode(Mode m) {
  return index_of(kModes, m);
}
uint16_t encode(Fault f) {
  return index_of(kFaults, f);
}
uint16_t encode(const AxisFlags& f) {
  return static_cast<uint16_t>((f.enabled ? kStEnabled : 0) | (f.moving ? kStMoving : 0) |
                               (f.in_position ? kStInPosition : 0) | (f.fault ? kStFault : 0) |
                               (f.homed ? kStHomed : 0));
}
std::optional<Command> decode_command(uint16_t v) {
  if (v >= kCommands.size()) return std::nullopt;
  return kCommands[v];
}
Mode decode_mode(uint16_t v) {
  return v < kModes.size() ? kModes[v] : Mode::kIdle;
}
Fault decode_fault(uint16_t v) {
  return v < kFaults.size() ? kFaults[v] : Fault::kDriveError;
}
AxisFlags decode_flags(uint16_t bits) {
  return {(bits & kStEnabled) != 0, (bits & kStMoving) != 0, (bits & kStInPosition) != 0,
          (bits & kStFault) != 0, (bits & kStHomed) != 0};
}

}  // namespace regs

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
      if (rate_dps_ == 0) fault_ = Fault::kNone;
      return std::nullopt;
    case Command::kEmergencyStop:
      start_stop(limits_.max_accel_dps2);
      fault_ = Fault::kEmergencyStop;
      return std::nullopt;
    case Command::kStop:
      if (auto v = check_command(limits_, axis, cmd)) return v;
      start_stop(cmd.accel_dps2 > 0 ? cmd.accel_dps2 : limits_.max_accel_dps2);
      return std::nullopt;
    default:
      break;
  }
  // Motion commands: refused while faulted or disabled, and when beyond the limits.
  if (fault_ != Fault::kNone)
    return violation(fault_, axis,
                     std::string("fault latched (") + fault_name(fault_) +
                         "): reset it before commanding motion");
  if (!enabled_) return violation(Fault::kNotEnabled, axis, "axis is disabled");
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
      mode_ = cmd.command == Command::kHome ? Mode::kHoming : Mode::kPosition;
      break;
    case Command::kRate:
      cmd_rate_dps_ = c.rate_dps;
      mode_ = Mode::kRate;
      break;
    case Command::kSine:
      target_deg_ = c.target_deg;
      sine_amp_deg_ = c.amplitude_deg;
      sine_freq_hz_ = c.frequency_hz;
      sine_phase_deg_ = c.phase_deg;
      sine_t0_s_ = t_s_;
      mode_ = Mode::kSine;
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
  mode_ = (rate_dps_ == 0) ? Mode::kIdle : Mode::kStopping;
  if (mode_ == Mode::kIdle) target_deg_ = pos_deg_;
}

void AxisDynamics::fault_stop(Fault code) {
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
    if (mode_ == Mode::kIdle || mode_ == Mode::kStopping) {
      mode_ = Mode::kIdle;
      stuck_s_ = 0;
    } else if ((stuck_s_ += dt) > kFollowingErrorS) {
      fault_stop(Fault::kFollowingError);
    }
    return;
  }
  if (settling_) {
    settle_s_ += dt;
    if (settle_s_ >= kSettleS) {
      settling_ = false;
      pos_deg_ = target_deg_;
      rate_dps_ = 0;
      if (mode_ == Mode::kHoming) homed_ = true;
      mode_ = Mode::kIdle;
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
    case Mode::kIdle:
      rate_dps_ = 0;
      return;
    case Mode::kStopping:
      v_des = 0;
      break;
    case Mode::kRate:
      v_des = cmd_rate_dps_;
      break;
    case Mode::kPosition:
    case Mode::kHoming: {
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
    case Mode::kSine: {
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
    fault_ = Fault::kPositionLimit;
    mode_ = Mode::kIdle;
    target_deg_ = pos_deg_;
  }
  if (mode_ == Mode::kStopping && rate_dps_ == 0) {
    mode_ = Mode::kIdle;
    target_deg_ = pos_deg_;
  }
}

}  // namespace hilbench::turntable
