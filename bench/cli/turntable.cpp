// hilbench turntable: manual work on the table, one command at a time.
#include <chrono>
#include <cstdio>
#include <map>
#include <thread>

#include "command.hpp"
#include "hilbench/turntable/client.hpp"

namespace hilbench::cli {

namespace {

struct ManualCommand {
  std::string uri, action, axis = "all";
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

int cmd_turntable(const ManualCommand& m) {
  using turntable::Command;
  auto table = turntable::make_turntable_client(m.uri);
  table->connect(0);  // manual work: no watchdog between invocations
  std::vector<int> axes;
  for (int a = 0; a < turntable::kAxes; ++a)
    if (m.axis == "all" || m.axis == turntable::kAxisNames[a]) axes.push_back(a);
  if (axes.empty())
    throw std::runtime_error("--axis: '" + m.axis + "' is not roll, pitch, yaw or all");
  static const std::map<std::string, Command> kActions = {
      {"move", Command::kMove},           {"rate", Command::kRate},
      {"sine", Command::kSine},           {"stop", Command::kStop},
      {"estop", Command::kEmergencyStop}, {"home", Command::kHome},
      {"reset", Command::kFaultReset},    {"enable", Command::kEnable},
      {"disable", Command::kDisable}};
  if (m.action != "status") {
    const auto it = kActions.find(m.action);
    if (it == kActions.end()) throw std::runtime_error("unknown action '" + m.action + "'");
    const bool per_axis = it->second == Command::kMove || it->second == Command::kRate ||
                          it->second == Command::kSine;
    if (per_axis && axes.size() != 1)
      throw std::runtime_error(m.action + " needs --axis roll|pitch|yaw");
    for (int a : axes) {
      const auto& lim = table->limits()[a];
      turntable::AxisCommand c;
      c.command = it->second;
      c.target_deg = m.target;
      c.rate_dps = m.rate != 0 ? m.rate : (it->second == Command::kMove ? lim.max_rate_dps / 2 : 0);
      c.accel_dps2 = m.accel > 0 ? m.accel : lim.max_accel_dps2 / 2;
      if (it->second == Command::kStop && m.accel <= 0)
        c.accel_dps2 = 0;  // the controller's maximum
      c.amplitude_deg = m.amplitude;
      c.frequency_hz = m.frequency;
      c.phase_deg = m.phase;
      table->command(a, c);
    }
    if (m.wait && (it->second == Command::kMove || it->second == Command::kHome))
      for (int i = 0; i < 6000; ++i) {
        const auto s = table->poll();
        bool done = true;
        for (int a : axes) done = done && s.axes[a].in_position();
        if (done) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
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
    sub_.add_option("--axis", mc_.axis, "roll | pitch | yaw | all")->default_val("all");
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
