// hilbench turntable: manual work on the table, one command at a time.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <map>
#include <thread>

#include "command.hpp"
#include "hilbench/turntable/client.hpp"

namespace hilbench::cli {

namespace {

struct ManualCommand {
  std::string uri, action, axis;  // axis empty: every axis, where the action allows it
  double target = 0, rate = 0, accel = 0, amplitude = 0, frequency = 0, phase = 0;
  bool wait = false;
};

void print_table_state(const turntable::TableState& s) {
  std::printf("controller time %.3f s%s%s%s\n", s.controller_time_s,
              s.table.remote ? ", remote" : ", LOCAL",
              s.table.watchdog_tripped ? ", WATCHDOG TRIPPED" : "",
              s.table.emergency_stop ? ", EMERGENCY STOP" : "");
  std::printf("%-6s %12s %12s %12s %-9s %-8s %s\n", "axis", "position_deg", "rate_dps",
              "target_deg", "mode", "state", "fault");
  for (int a = 0; a < turntable::kAxes; ++a) {
    const auto& x = s.axes[a];
    std::string st = x.flags.enabled ? "" : "disabled ";
    if (x.in_position())
      st += "in-pos";
    else if (x.flags.moving)
      st += "moving";
    if (x.flags.homed) st += " homed";
    std::printf("%-6s %12.3f %12.3f %12.3f %-9s %-8s %s\n", turntable::kAxisNames[a],
                x.position_deg, x.rate_dps, x.target_deg, turntable::mode_name(x.mode), st.c_str(),
                x.fault == turntable::Fault::kNone ? "-" : turntable::fault_name(x.fault));
  }
}

// Why an axis cannot take a motion command now, in the operator's words ("" when it can).
std::string not_ready(const turntable::TableState& s, int a) {
  const std::string name = turntable::kAxisNames[a];
  const auto& x = s.axes[a];
  if (s.table.emergency_stop || x.fault == turntable::Fault::kEmergencyStop)
    return name + " is e-stopped: reset first (turntable ... reset)";
  if (x.faulted())
    return name + " has a fault (" + turntable::fault_name(x.fault) +
           "): reset first (turntable ... reset)";
  if (!x.flags.enabled) return name + " is disabled: enable first (turntable ... enable)";
  if (!s.table.remote) return "the controller is in LOCAL control: switch it to remote";
  return "";
}

// How long a move (or homing) of these axes should take at most: its trapezoid, twice, plus 10 s.
double expected_motion_s(const turntable::TableState& s, const turntable::TableLimits& lim,
                         const std::vector<int>& axes, const turntable::AxisCommand& c) {
  double longest_s = 0;
  for (int a : axes) {
    const double to = c.command == turntable::Command::kHome ? 0 : c.target_deg;
    const double rate =
        c.command == turntable::Command::kHome ? lim[a].max_rate_dps / 2 : c.rate_dps;
    const double accel = c.accel_dps2 > 0 ? c.accel_dps2 : lim[a].max_accel_dps2;
    if (rate > 0 && accel > 0)
      longest_s = std::max(longest_s, std::abs(to - s.axes[a].position_deg) / rate + rate / accel);
  }
  return 2 * longest_s + 10;
}

// Brings the axes to rest at the controller's maximum deceleration and waits (30 s at most).
bool stop_axes(turntable::TurntableClient& table, const std::vector<int>& axes) {
  turntable::AxisCommand stop;
  stop.command = turntable::Command::kStop;
  stop.accel_dps2 = 0;
  for (int a : axes) table.command(a, stop);
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (std::chrono::steady_clock::now() < until) {
    const auto s = table.poll();
    bool rest = true;
    for (int a : axes) rest = rest && !s.axes[a].flags.moving && s.axes[a].rate_dps == 0;
    if (rest) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

// --wait: until the axes are in position, a fault, the time the motion should take, or a signal.
// Progress on stderr. Every way out but arrival stops the axes first.
int wait_for_motion(turntable::TurntableClient& table, const std::vector<int>& axes,
                    double limit_s) {
  const bool tty = isatty(STDERR_FILENO);
  const auto t0 = std::chrono::steady_clock::now();
  double next_report_s = 0;
  auto stop_and = [&](int rc, const std::string& why) {
    std::fprintf(stderr, "%s%s: stopping the axes\n", tty ? "\n" : "", why.c_str());
    if (!stop_axes(table, axes)) {
      std::fprintf(stderr,
                   "hilbench: the axes did not come to rest within 30 s: check the table\n");
      return 2;
    }
    return rc;
  };
  for (;;) {
    const auto s = table.poll();
    const double t_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    bool done = true;
    for (int a : axes) {
      if (s.axes[a].faulted())
        return stop_and(2, std::string(turntable::kAxisNames[a]) + ": fault " +
                               turntable::fault_name(s.axes[a].fault));
      done = done && s.axes[a].in_position();
    }
    if (done) {
      if (tty) std::fprintf(stderr, "\n");
      return 0;
    }
    if (const int sig = stop_signal())
      return stop_and(128 + sig, sig == SIGINT ? "interrupted (SIGINT)" : "terminated (SIGTERM)");
    if (t_s > limit_s) {
      char b[96];
      std::snprintf(b, sizeof b, "still moving after %.0f s (the move should take less)", t_s);
      return stop_and(2, b);
    }
    if (t_s >= next_report_s) {
      std::string line;
      char b[96];
      for (int a : axes) {
        std::snprintf(b, sizeof b, "%s%s %.2f deg -> %.2f deg at %.2f deg/s",
                      line.empty() ? "" : ", ", turntable::kAxisNames[a], s.axes[a].position_deg,
                      s.axes[a].target_deg, s.axes[a].rate_dps);
        line += b;
      }
      std::fprintf(stderr, tty ? "\r%s (%.0f s)   " : "%s (%.0f s)\n", line.c_str(), t_s);
      next_report_s = t_s + (tty ? 0.2 : 2.0);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

int cmd_turntable(const ManualCommand& m) {
  using turntable::Command;
  static const std::map<std::string, Command> kActions = {
      {"move", Command::kMove},           {"rate", Command::kRate},
      {"sine", Command::kSine},           {"stop", Command::kStop},
      {"estop", Command::kEmergencyStop}, {"home", Command::kHome},
      {"reset", Command::kFaultReset},    {"enable", Command::kEnable},
      {"disable", Command::kDisable}};
  // What the command means is checked before anything connects.
  const auto it = kActions.find(m.action);
  if (m.action != "status" && it == kActions.end())
    throw std::runtime_error("unknown action '" + m.action + "'");
  const bool per_axis =
      it != kActions.end() && (it->second == Command::kMove || it->second == Command::kRate ||
                               it->second == Command::kSine);
  if (per_axis && (m.axis.empty() || m.axis == "all"))
    throw std::runtime_error(m.action + " needs --axis roll|pitch|yaw (one axis at a time)");
  std::vector<int> axes;
  for (int a = 0; a < turntable::kAxes; ++a)
    if (m.axis.empty() || m.axis == "all" || m.axis == turntable::kAxisNames[a]) axes.push_back(a);
  if (axes.empty())
    throw std::runtime_error("--axis: '" + m.axis + "' is not roll, pitch, yaw or all");
  auto table = turntable::make_turntable_client(m.uri);
  table->connect(0);  // manual work: no watchdog between invocations
  if (m.action != "status") {
    const Command command = it->second;
    const bool motion = per_axis || command == Command::kHome;
    if (m.wait && motion && !(command == Command::kMove || command == Command::kHome))
      throw std::runtime_error("--wait is for move and home (" + m.action + " does not end)");
    const auto before = table->poll();
    if (motion)
      for (int a : axes)
        if (const std::string why = not_ready(before, a); !why.empty())
          throw std::runtime_error(why);
    turntable::AxisCommand c;
    for (int a : axes) {
      const auto& lim = table->limits()[a];
      c = {};
      c.command = command;
      c.target_deg = m.target;
      c.rate_dps = m.rate != 0 ? m.rate : (command == Command::kMove ? lim.max_rate_dps / 2 : 0);
      c.accel_dps2 = m.accel > 0 ? m.accel : lim.max_accel_dps2 / 2;
      if (command == Command::kStop && m.accel <= 0) c.accel_dps2 = 0;  // the controller's maximum
      c.amplitude_deg = m.amplitude;
      c.frequency_hz = m.frequency;
      c.phase_deg = m.phase;
      table->command(a, c);
    }
    if (m.wait && motion) {
      const int rc =
          wait_for_motion(*table, axes, expected_motion_s(before, table->limits(), axes, c));
      print_table_state(table->poll());
      return rc;
    }
  }
  print_table_state(table->poll());
  return 0;
}

class TurntableCommand final : public Command {
 public:
  explicit TurntableCommand(CLI::App& app)
      : Command(app, "turntable", "Manual turntable work: print the state or send one command") {
    sub_.add_option("--connect", mc_.uri,
                    "Turntable URI (modbus-tcp://HOST:PORT?unit=N, "
                    "modbus-rtu:///dev/X?baud=B&parity=N&unit=N or can://can0?nodes=1,2,3)")
        ->required();
    sub_.add_option("action", mc_.action,
                    "status | move | rate | sine | stop | estop | home | reset | enable | disable")
        ->required()
        ->check(CLI::IsMember({"status", "move", "rate", "sine", "stop", "estop", "home", "reset",
                               "enable", "disable"}));
    sub_.add_option("--axis", mc_.axis,
                    "roll | pitch | yaw | all; move, rate and sine need one axis, the other "
                    "actions default to all");
    sub_.add_option("--target", mc_.target, "move: target; sine: offset (deg)");
    sub_.add_option(
        "--rate", mc_.rate,
        "move: peak rate; rate: the rate (deg/s; default half the axis maximum for move)");
    sub_.add_option("--accel", mc_.accel,
                    "acceleration, deg/s^2 (default half the axis maximum; stop: the maximum)");
    sub_.add_option("--amplitude", mc_.amplitude, "sine amplitude, deg");
    sub_.add_option("--frequency", mc_.frequency, "sine frequency, Hz");
    sub_.add_option("--phase", mc_.phase, "sine phase, deg");
    sub_.add_flag("--wait", mc_.wait, "move/home: wait until in position");
  }
  int run() override { return cmd_turntable(mc_); }

 private:
  ManualCommand mc_;
};

}  // namespace

std::unique_ptr<Command> add_turntable(CLI::App& app) {
  return std::make_unique<TurntableCommand>(app);
}

}  // namespace hilbench::cli
