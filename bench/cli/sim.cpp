// hilbench sim turntable: the simulated table on its own, for clients that are not in lockstep;
// hilbench sim bench: the whole simulated bench on the host's clock, with a station file.
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <thread>

#include "command.hpp"
#include "hilbench/analysis/field.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/core/serial.hpp"
#include "hilbench/turntable/cia402_sim.hpp"
#include "hilbench/turntable/sim.hpp"

namespace hilbench::cli {

namespace {

int cmd_sim_turntable(const std::string& listen, const std::string& sim_config, double time_scale) {
  const bench::SimConfig cfg = bench::load_sim_config(
      sim_config.empty() ? app::fixtures_dir() + "/sim/default.yaml" : sim_config);
  auto u = turntable::parse_turntable_uri(listen);
  // modbus-rtu://pty: a pseudo-terminal pair; the simulator takes one end, a person the other.
  std::unique_ptr<core::NullModem> cable;
  std::string peer;
  if (u.rtu() && u.device == "pty") {
    cable = std::make_unique<core::NullModem>();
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
    for (const int sig : {SIGINT, SIGTERM, SIGHUP}) std::signal(sig, [](int) { std::_Exit(0); });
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
  for (const int sig : {SIGINT, SIGTERM, SIGHUP}) std::signal(sig, [](int) { std::_Exit(0); });
  for (;;) std::this_thread::sleep_for(std::chrono::seconds(1));
}

}  // namespace

// The whole simulated bench on the host's clock, as hardware would be: the table on Modbus TCP,
// each unit and the receiver on a pty, and a station file naming them for `run --station-config`
// or `station --station-config` (the hardware path, motion confirmation included).
SimBench::SimBench(const std::string& station_file, const std::string& sim_config, uint64_t seed,
                   bool utc_from_config)
    : station_file_(station_file), table_file_(station_file + ".table.yaml"), clock_(1.0) {
  const std::string cfg_path =
      sim_config.empty() ? app::fixtures_dir() + "/sim/default.yaml" : sim_config;
  bench::SimConfig cfg = bench::load_sim_config(cfg_path);
  if (!utc_from_config) {
    // The receiver tells the host's time, as a real one would (its clock is GNSS time): the
    // simulated day and time of day from the host's UTC now, which t = 0 of the wall clock is.
    const auto now = std::chrono::system_clock::now();
    const double unix_s = std::chrono::duration<double>(now.time_since_epoch()).count();
    const std::time_t secs = static_cast<std::time_t>(unix_s);
    std::tm utc{};
    ::gmtime_r(&secs, &utc);
    char date[16];
    std::strftime(date, sizeof date, "%Y-%m-%d", &utc);
    cfg.site.date = date;
    cfg.site.start_utc_s = std::fmod(unix_s, 86400.0);
  }
  refuse_to_overwrite(station_file_, false);
  refuse_to_overwrite(table_file_, false);
  field_ = std::make_unique<analysis::ReferenceField>(app::magnetic_dir());
  world_ = std::make_unique<bench::SimWorld>(cfg, clock_, *field_, seed);
  world_->start();
  bench::SimWorld& world = *world_;
  std::string yaml = "# Written by hilbench sim bench: valid while it runs.\nstation: sim-bench\n";
  yaml += "turntable: " + world.turntable_uri() + "\n";
  // The simulated table's limits, as a table config beside the station file (the sim config may
  // leave them at their defaults).
  {
    std::string t = "# Written by hilbench sim bench: the simulated table's limits.\nturntable:\n";
    const char* axes[3] = {"roll", "pitch", "yaw"};
    char b[200];
    for (int a = 0; a < 3; ++a) {
      const auto& l = cfg.table[a];
      std::snprintf(b, sizeof b,
                    "  %s: {min_deg: %.17g, max_deg: %.17g, continuous: %s, max_rate_dps: %.17g, "
                    "max_accel_dps2: %.17g}\n",
                    axes[a], l.min_deg, l.max_deg, l.continuous ? "true" : "false", l.max_rate_dps,
                    l.max_accel_dps2);
      t += b;
    }
    core::write_file(table_file_, t);
  }
  yaml +=
      "table_config: " + fs::absolute(table_file_).string() + "  # the simulated table's limits\n";
  yaml += "magnetometers:\n";
  for (size_t i = 0; i < world.magnetometers(); ++i)
    yaml += world.magnetometer_bus_id(i) < 0
                ? "  - {port: " + world.magnetometer_path(i) + "}\n"
                : "  - {bus: " + world.magnetometer_path(i) +
                      ", device_id: " + std::to_string(world.magnetometer_bus_id(i)) + "}\n";
  yaml += "gnss: {port: " + world.gnss_path() + "}\n";
  // Whole or not at all (written beside and renamed): whoever waits for the file reads it whole.
  core::write_file(station_file_, yaml);
}

SimBench::~SimBench() {
  world_->stop();
  std::error_code ec;
  fs::remove(station_file_, ec);  // it names ptys that are gone
  fs::remove(table_file_, ec);
}

namespace {

int cmd_sim_bench(const std::string& station_file, const std::string& sim_config, uint64_t seed,
                  bool utc_from_config) {
  SimBench sim(station_file, sim_config, seed, utc_from_config);
  std::printf(
      "simulated bench: turntable %s, %zu magnetometer(s), receiver %s\n"
      "station file: %s; Ctrl-C stops\n",
      sim.world().turntable_uri().c_str(), sim.world().magnetometers(),
      sim.world().gnss_path().c_str(), station_file.c_str());
  std::fflush(stdout);
  while (stop_signal() == 0) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  return 0;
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
    bench_ = sub_.add_subcommand(
        "bench",
        "The whole simulated bench on the host's clock (table, units, receiver) and a station "
        "file naming it, to try the hardware path: run or station --station-config FILE");
    bench_
        ->add_option("--write-station", station_file_, "Station file to write (never overwritten)")
        ->required();
    bench_->add_option("--sim-config", sim_config_, "Simulator config YAML")
        ->check(CLI::ExistingFile);
    bench_->add_option("--seed", seed_, "Random seed of the simulation")->default_val(1);
    bench_->add_flag("--utc-from-config", utc_from_config_,
                     "The receiver's time from the sim config's site date (08:00 UTC at start) "
                     "instead of the host's UTC");
  }
  int run() override {
    if (bench_->parsed()) return cmd_sim_bench(station_file_, sim_config_, seed_, utc_from_config_);
    return cmd_sim_turntable(listen_, sim_config_, time_scale_);
  }

 private:
  CLI::App* bench_ = nullptr;
  std::string listen_, sim_config_, station_file_;
  uint64_t seed_ = 1;
  double time_scale_ = 1;
  bool utc_from_config_ = false;
};

}  // namespace

std::unique_ptr<Command> add_sim(CLI::App& app) {
  return std::make_unique<SimCommand>(app);
}

}  // namespace hilbench::cli
