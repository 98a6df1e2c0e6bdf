// hilbench doctor: a station checked before a shift (bench/src/doctor.cpp), as text or JSON.
#include <stdlib.h>

#include <cstdio>
#include <filesystem>

#include "command.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/doctor.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::cli {

namespace {

class DoctorCommand final : public Command {
 public:
  explicit DoctorCommand(CLI::App& app)
      : Command(app, "doctor",
                "Check a station before a shift, moving nothing: ports, units, receiver, "
                "turntable (limits, watchdog), database and outbox, disk, display") {
    auto* st = sub_.add_option("--station-config", o_.station_config, "The station file to check")
                   ->check(CLI::ExistingFile);
    auto* sim =
        sub_.add_flag("--sim", sim_,
                      "Check a simulated bench instead (the devices of `sim bench`, started "
                      "for the check): the doctor's own smoke test")
            ->excludes(st);
    sub_.add_option("--sim-config", sim_config_, "With --sim: the simulator config")
        ->needs(sim)
        ->check(CLI::ExistingFile);
    sub_.add_option("--unit", o_.units,
                    "The serial expected of each magnetometer, in the station file's order "
                    "(repeat)");
    db_ = add_db_option(sub_, o_.db, true);
    sub_.add_option("--runs", o_.runs_dir, "The runs folder whose free space is checked")
        ->default_val("runs");
    sub_.add_option("--gnss-wait", o_.gnss_wait_s,
                    "Seconds the receiver may take to give a fix with its date")
        ->default_val(10)
        ->check(finite_in(1, 600));
    sub_.add_option("--format", format_, "text or json")
        ->default_val("text")
        ->check(CLI::IsMember({"text", "json"}));
  }

  int run() override {
    if (!sim_ && o_.station_config.empty())
      throw CLI::RequiredError("--station-config FILE or --sim");
    std::unique_ptr<SimBench> bench;
    std::string tmp;
    if (sim_) {
      char dir[] = "/tmp/hilbench-doctor-XXXXXX";
      if (!::mkdtemp(dir)) throw Error("cannot make a folder in /tmp");
      tmp = dir;
      o_.station_config = tmp + "/station.yaml";
      bench = std::make_unique<SimBench>(o_.station_config, sim_config_, 1, false);
    }
    o_.db = resolve_db(db_, o_.db, o_.station_config, sim_);
    o_.profiles_dir = app::fixtures_dir() + "/profiles";
    const auto checks = bench::run_doctor(o_);
    bench.reset();
    if (!tmp.empty()) fs::remove_all(tmp);
    const auto j = bench::doctor_json(checks);
    if (format_ == "json") {
      std::printf("%s\n", j.dump(2).c_str());
    } else {
      for (const auto& c : checks) {
        std::printf("%-5s %s: %s\n",
                    c.status == "ok"     ? "ok"
                    : c.status == "warn" ? "WARN"
                                         : "FAIL",
                    c.name.c_str(), c.found.c_str());
        if (!c.todo.empty()) std::printf("      -> %s\n", c.todo.c_str());
      }
      std::printf("%s\n", j["ok"].get<bool>() ? "doctor: the station is ready"
                                              : "doctor: not ready (FAIL above)");
    }
    return j["ok"].get<bool>() ? 0 : 1;
  }

 private:
  bench::DoctorOptions o_;
  CLI::Option* db_ = nullptr;
  bool sim_ = false;
  std::string sim_config_;
  std::string format_;
};

}  // namespace

std::unique_ptr<Command> add_doctor(CLI::App& app) {
  return std::make_unique<DoctorCommand>(app);
}

}  // namespace hilbench::cli
