// hilbench sim turntable: the simulated table on its own, for clients that are not in lockstep.
#include <csignal>
#include <cstdio>
#include <thread>

#include "command.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/core/paths.hpp"
#include "hilbench/sensors/serial.hpp"
#include "hilbench/turntable/cia402_sim.hpp"
#include "hilbench/turntable/sim.hpp"

namespace hilbench::cli {

namespace {

int cmd_sim_turntable(const std::string& listen, const std::string& sim_config, double time_scale) {
  const bench::SimConfig cfg = bench::load_sim_config(
      sim_config.empty() ? core::fixtures_dir() + "/sim/default.yaml" : sim_config);
  auto u = turntable::parse_turntable_uri(listen);
  // modbus-rtu://pty: a pseudo-terminal pair; the simulator takes one end, a person the other.
  std::unique_ptr<sensors::NullModem> cable;
  std::string peer;
  if (u.rtu() && u.device == "pty") {
    cable = std::make_unique<sensors::NullModem>();
    u.device = cable->path_a();
    peer = cable->path_b();
  }
  // Its clients are not in lockstep with it: the host's clock, scaled.
  core::WallClock clock(time_scale);
  turntable::SimulatedTable table(cfg.table, clock);
  if (u.can()) {
    turntable::CanTableServer drives(table, u.interface, u.nodes);
    drives.start();
    std::printf(
        "simulated CiA 402 drives serving %s (objects and PDOs: turntable/CANOPEN.md); "
        "Ctrl-C stops\n",
        drives.uri().c_str());
    std::fflush(stdout);
    std::signal(SIGINT, [](int) { std::_Exit(0); });
    std::signal(SIGTERM, [](int) { std::_Exit(0); });
    for (;;) std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  turntable::ModbusTableServer server(table, u);
  server.start();
  std::string where = server.uri();
  if (!peer.empty()) where = "modbus-rtu://" + peer + where.substr(where.find('?'));
  std::printf(
      "simulated turntable serving %s (register map: turntable/REGISTERS.md); Ctrl-C stops\n",
      where.c_str());
  std::fflush(stdout);
  std::signal(SIGINT, [](int) { std::_Exit(0); });
  std::signal(SIGTERM, [](int) { std::_Exit(0); });
  for (;;) std::this_thread::sleep_for(std::chrono::seconds(1));
}

class SimCommand final : public Command {
 public:
  explicit SimCommand(CLI::App& app) : Command(app, "sim", "Serve a simulated device standalone") {
    sub_.require_subcommand(1);
    auto* t = sub_.add_subcommand(
        "turntable", "Simulated 3-axis table: Modbus TCP or RTU, or CiA 402 drives on CAN");
    t->add_option("--listen", listen_,
                  "URI: modbus-tcp://127.0.0.1:1502 (port 0: a free one), "
                  "modbus-rtu:///dev/X?baud=B&parity=N&unit=N, modbus-rtu://pty (a new "
                  "pseudo-terminal), or can://vcan0?nodes=1,2,3 (simulated CiA 402 drives on a "
                  "SocketCAN bus)")
        ->required();
    t->add_option("--sim-config", sim_config_, "Simulator config YAML (its turntable limits)");
    t->add_option("--time-scale", time_scale_,
                  "Simulated seconds per wall second (its clients are not in lockstep with it: "
                  "the host's clock, scaled)")
        ->default_val(1)
        ->check(finite_in(0.001, 1e6));
  }
  int run() override { return cmd_sim_turntable(listen_, sim_config_, time_scale_); }

 private:
  std::string listen_, sim_config_;
  double time_scale_ = 1;
};

}  // namespace

std::unique_ptr<Command> add_sim(CLI::App& app) {
  return std::make_unique<SimCommand>(app);
}

}  // namespace hilbench::cli
