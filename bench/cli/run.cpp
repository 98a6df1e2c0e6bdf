// hilbench run and hilbench demo.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>

#include "command.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/progress.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::cli {

namespace {

// The simulation's seed, for run and demo alike.
void add_seed(CLI::App& sub, uint64_t& seed) {
  sub.add_option("--seed", seed, "Random seed of the simulation (0 to 2^64-1)")
      ->default_val(1)
      ->check(CLI::NonNegativeNumber);
}

class RunCommand final : public Command {
 public:
  explicit RunCommand(CLI::App& app)
      : Command(app, "run",
                "Run a profile, on simulated devices (--sim) or on the bench's hardware") {
    sub_.add_option(
            "profile", ro_.profile_path,
            "Profile YAML (shipped ones and their format: " + app::fixtures_dir() + "/profiles/)")
        ->required()
        ->check(CLI::ExistingFile);
    sub_.add_option("--out", ro_.out_dir, "Run folder to create (never overwritten)")->required();
    auto* sim = sub_.add_flag(
        "--sim", ro_.sim,
        "Simulated turntable and sensors (Modbus on 127.0.0.1, sensors on ptys), in lockstep "
        "virtual time (docs/lockstep.md)");
    sub_.add_option("--sim-config", ro_.sim_config,
                    "Simulator config YAML (default " + app::fixtures_dir() +
                        "/sim/default.yaml; four_units.yaml: four units, rs485_bus.yaml: four on "
                        "one RS-485 line)")
        ->needs(sim);
    add_seed(sub_, ro_.seed);
    sub_.add_option("--time-scale", ro_.time_scale,
                    "With --sim: pace the lockstep clock to at most K simulated seconds per wall "
                    "second, to watch a run (default 0: as fast as the host allows). Changes no "
                    "number of the run")
        ->default_val(0)
        ->check(finite_in(0, 1e6))
        ->needs(sim);
    tt_ = sub_.add_option(
        "--turntable", ro_.turntable_uri,
        "Turntable URI: modbus-tcp://HOST:PORT?unit=N, "
        "modbus-rtu:///dev/ttyUSB0?baud=B&parity=N|E|O&unit=N or can://can0?nodes=1,2,3 (CiA 402 "
        "drives of roll, pitch, yaw). With --sim only can://IF: the simulated drives serve there");
    hm_ = sub_.add_option("--hmr2300r", ro_.magnetometer_devs,
                          "HMR2300R serial device (repeat for several units, each on its own port)")
              ->excludes(sim);
    bn_ = sub_.add_option("--bn250", ro_.gnss_dev, "BN-250 serial device")->excludes(sim);
    sub_.add_option("--unit", ro_.unit,
                    "Name of the unit under test in the record (default: the serial number the "
                    "magnetometer reports)");
    sub_.add_option("--station", ro_.station,
                    "Test station ID (default: the station file's, else unknown)");
    sub_.add_option("--operator", ro_.operator_name, "Operator name")->default_val("unknown");
    auto* quiet = sub_.add_flag("--quiet", quiet_, "No progress display (warnings still)");
    sub_.add_flag("--verbose", verbose_,
                  "Show the detail run.log keeps (limits read, units identified, counts, each "
                  "measurement)")
        ->excludes(quiet);
    sub_.add_flag("--compress", ro_.compress,
                  "Write the per-sample CSVs as .csv.gz (mag, truth, table, filtered; gzip, which "
                  "pandas reads as it is): a long run's folder ~4x smaller");
    sub_.add_option("--verify-with", ro_.verify_with,
                    "Second pass: apply this calibration.json (e.g. a calibration run's) and "
                    "report its residual")
        ->check(CLI::ExistingFile);
    sub_.add_option("--table-config", ro_.table_config,
                    "Hardware: the table's limits (YAML, as " + app::fixtures_dir() +
                        "/tables/example.yaml)")
        ->excludes(sim);
    sub_.add_flag("--yes", yes_, "Hardware: move without asking for confirmation")->excludes(sim);
    st_ = sub_.add_option(
                  "--station-config", ro_.station_config,
                  "The station file naming the turntable, the units, the receiver and the "
                  "table's limits (as " +
                      app::fixtures_dir() +
                      "/stations/example.yaml); with --sim: the "
                      "station's ID and its places for units (the sim config's units must fit)")
              ->check(CLI::ExistingFile)
              ->excludes(tt_)
              ->excludes(hm_)
              ->excludes(bn_);
    db_ = add_db_option(sub_, ro_.db_path, true);
  }

  int run() override {
    ro_.db_path = resolve_db(db_, ro_.db_path, ro_.station_config, ro_.sim);
    if (!ro_.sim && st_->empty() && (tt_->empty() || hm_->empty() || bn_->empty()))
      throw Error(
          "run: give --sim, --station-config FILE, or all of --turntable, --hmr2300r and --bn250");
    ro_.confirm_motion = [yes = yes_](const bench::Profile& p, const std::string& uri) {
      if (yes) return true;
      if (!isatty(STDIN_FILENO)) {
        std::fprintf(
            stderr, "hilbench: real motion needs confirmation: run at a terminal, or pass --yes\n");
        return false;
      }
      std::fprintf(
          stderr,
          "About to move the turntable at %s through %zu steps of profile '%s' (about %.0f s).\n"
          "Is the table clear and the unit mounted? Type yes to move: ",
          uri.c_str(), p.steps.size(), p.name.c_str(), p.nominal_duration_s());
      std::string answer;
      std::getline(std::cin, answer);
      return answer == "yes";
    };
    ro_.stop = signal_stop();
    bench::TerminalProgress progress(quiet_, verbose_);
    ro_.observers.insert(ro_.observers.begin(), &progress);
    return print_result(bench::run_profile(ro_));
  }

 private:
  bench::RunOptions ro_;
  bool yes_ = false, quiet_ = false, verbose_ = false;
  CLI::Option *tt_ = nullptr, *hm_ = nullptr, *bn_ = nullptr, *st_ = nullptr, *db_ = nullptr;
};

class DemoCommand final : public Command {
 public:
  explicit DemoCommand(CLI::App& app)
      : Command(app, "demo",
                "Simulated acceptance run into a fresh folder under runs/; prints the verdict") {
    add_seed(sub_, ro_.seed);
    db_ = add_db_option(sub_, ro_.db_path, true);
  }
  int run() override {
    ro_.db_path = resolve_db(db_, ro_.db_path, "", true);
    ro_.profile_path = app::fixtures_dir() + "/profiles/acceptance.yaml";
    ro_.sim = true;
    ro_.station = "sim";
    ro_.operator_name = "demo";
    fs::create_directories("runs");
    ro_.out_dir = fresh_run_dir("runs");
    ro_.stop = signal_stop();
    bench::TerminalProgress progress(false, false);
    ro_.observers.insert(ro_.observers.begin(), &progress);
    return print_result(bench::run_profile(ro_));
  }

 private:
  bench::RunOptions ro_;
  CLI::Option* db_ = nullptr;
};

}  // namespace

std::unique_ptr<Command> add_run(CLI::App& app) {
  return std::make_unique<RunCommand>(app);
}
std::unique_ptr<Command> add_demo(CLI::App& app) {
  return std::make_unique<DemoCommand>(app);
}

}  // namespace hilbench::cli
