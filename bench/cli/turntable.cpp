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
#include "hilbench/app/lock.hpp"
#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/turntable/client.hpp"

namespace hilbench::cli {

namespace {

struct ManualCommand {
  std::string uri, action, axis;  // axis empty: every axis, where the action allows it
  double target = 0, rate = 0, accel = 0, amplitude = 0, frequency = 0, phase = 0;
  double for_s = 0;  // rate and sine: how long (0: until a signal)
  bool wait = false;
};

// The table stops by itself this long after the manual command's process stops feeding it.
constexpr double kManualWatchdog_s = 1.0;

void print_table_state(const turntable::TableState& s) {
  std::string wd;
  if (s.table.watchdog_timeout_s == 0)
    wd = ", watchdog off";
  else if (s.table.watchdog_timeout_s > 0)
    wd = ", watchdog " + std::to_string(std::lround(s.table.watchdog_timeout_s * 1000)) + " ms";
  std::printf("controller time %.3f s%s%s%s%s%s\n", s.controller_time_s,
              s.table.remote ? ", remote" : ", LOCAL", wd.c_str(),
              s.table.owned ? ", controlled by a client" : "",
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

// Until the axes are in position (move, home) or for_s has passed (rate, sine: 0 = until a
// signal), a fault, the time a move should take, or a signal. Progress on stderr. Every way out
// but a move's arrival stops the axes first.
int wait_for_motion(turntable::TurntableClient& table, const std::vector<int>& axes, double limit_s,
                    bool until_in_position, double for_s) {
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
    if (until_in_position && done) {
      if (tty) std::fprintf(stderr, "\n");
      return 0;
    }
    if (!until_in_position && for_s > 0 && t_s >= for_s) {
      char b[64];
      std::snprintf(b, sizeof b, "%.1f s done", for_s);
      return stop_and(0, b);
    }
    if (const int sig = stop_signal()) return stop_and(128 + sig, bench::stop_signal_reason(sig));
    if (until_in_position && t_s > limit_s) {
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
    throw Error("unknown action '" + m.action + "'");
  const bool per_axis =
      it != kActions.end() && (it->second == Command::kMove || it->second == Command::kRate ||
                               it->second == Command::kSine);
  if (per_axis && (m.axis.empty() || m.axis == "all"))
    throw Error(m.action + " needs --axis roll|pitch|yaw (one axis at a time)");
  std::vector<int> axes;
  for (int a = 0; a < turntable::kAxes; ++a)
    if (m.axis.empty() || m.axis == "all" || m.axis == turntable::kAxisNames[a]) axes.push_back(a);
  if (axes.empty()) throw Error("--axis: '" + m.axis + "' is not roll, pitch, yaw or all");
  auto table = turntable::make_turntable_client(m.uri);
  const bool stops = m.action == "stop" || m.action == "estop";
  if (m.action == "status" || stops) {
    // Reading writes nothing, and anyone may stop a table (the controller takes a stop from any
    // client): a run that owns it keeps its watchdog, remote mode and commands.
    table->observe();
    if (stops) {
      turntable::AxisCommand c;
      c.command = it->second;
      for (int a : axes) table->command(a, c);
    }
    print_table_state(table->poll());
    return 0;
  }
  if (m.for_s > 0 && !(m.action == "rate" || m.action == "sine"))
    throw Error("--for is for rate and sine (" + m.action + " ends by itself)");
  // Everything else takes the table: this host's lock on it first (refused while a run or
  // another manual command holds it), then the controller's control.
  const app::DeviceLock lock(bench::turntable_lock_key(m.uri), "the turntable " + m.uri);
  const Command command = it->second;
  const bool motion = per_axis || command == Command::kHome;
  // Motion never outlives its process: the controller's watchdog armed, fed from here while the
  // table moves, the axes stopped when this command ends however it ends. The watchdog counts the
  // controller's time, which a simulated one may run faster than the host's. (CiA 402 drives carry
  // no time: on CAN the pace reads 1, and simulated drives faster than real time get a watchdog
  // too short for a 0.2 s heartbeat; tests/can/cli.sh runs them at real time.)
  double watchdog_s = 0;
  if (motion) {
    const auto t0 = std::chrono::steady_clock::now();
    table->observe();
    const double c0 = table->poll().controller_time_s;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const double wall_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double pace = (table->poll().controller_time_s - c0) / wall_s;
    watchdog_s = kManualWatchdog_s * std::clamp(pace, 1.0, 60.0);
  }
  table->connect(watchdog_s);
  struct Release {  // however this ends: moving axes stopped, then the controller handed back
    turntable::TurntableClient& t;
    bool motion;
    ~Release() {
      if (motion) t.stop_all();
      t.release();
    }
  } release{*table, motion};
  core::WallClock clock(1.0);
  std::unique_ptr<turntable::Heartbeat> heartbeat;
  if (motion) heartbeat = std::make_unique<turntable::Heartbeat>(*table, clock, 0.2);
  {
    const auto before = table->poll();
    if (motion)
      for (int a : axes)
        if (const std::string why = not_ready(before, a); !why.empty()) throw Error(why);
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
    if (motion) {
      const bool arrives = command == Command::kMove || command == Command::kHome;
      if (!arrives && m.for_s <= 0)
        std::fprintf(stderr, "%s until Ctrl-C (or SIGTERM, SIGHUP); --for S ends it after S s\n",
                     m.action.c_str());
      const int rc = wait_for_motion(
          *table, axes, expected_motion_s(before, table->limits(), axes, c), arrives, m.for_s);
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
    sub_.add_flag("--wait", mc_.wait,
                  "kept for scripts: move and home always wait until in position, rate and sine "
                  "until --for or a signal (the table never moves without this process feeding "
                  "its watchdog)");
    sub_.add_option("--for", mc_.for_s, "rate, sine: stop the axis after this many seconds")
        ->check(finite_non_negative());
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
