// hilbench validate: every check of a profile that needs no connection; writes nothing.
#include <cstdio>

#include "command.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/validate.hpp"

namespace hilbench::cli {

namespace {

class ValidateCommand final : public Command {
 public:
  explicit ValidateCommand(CLI::App& app)
      : Command(app, "validate",
                "Check a profile offline against a table's limits (or a sim config's, or a "
                "station's); exit 0 when it fits, 1 with file:line: reason lines; writes "
                "nothing") {
    sub_.add_option("profile", profile_, "Profile YAML")->required();
    auto* table = sub_.add_option("--table-config", table_config_,
                                  "A real table's limits (turntable: section)");
    auto* sim =
        sub_.add_option("--sim-config", sim_config_,
                        "A simulated world: its table's limits (default: " + app::fixtures_dir() +
                            "/sim/default.yaml when no other limits are given)");
    sub_.add_option("--station-config", station_config_,
                    "A station file: its devices' models against the profile, and its table "
                    "config unless --table-config is given");
    sub_.add_option("--verify-with", verify_with_, "A calibration.json a run would verify");
    table->excludes(sim);
  }

  int run() override {
    bench::OfflineInputs in;
    in.profile_path = profile_;
    in.table_config = table_config_;
    in.station_config = station_config_;
    in.verify_with = verify_with_;
    // Limits to check against: the table's given, else the station's, else a simulated world's.
    in.sim = !sim_config_.empty() || (table_config_.empty() && station_config_.empty());
    in.sim_config = sim_config_;
    const bench::OfflineCheck c = bench::check_offline(in);
    if (c.station_file && !in.sim && c.table_config.empty())
      std::printf("%s: names no table_config: the steps are checked against no table's limits\n",
                  c.station_file->file.c_str());
    constexpr size_t kShown = 50;  // a sphere of 60 points beyond a limit is 60 lines alike
    for (size_t i = 0; i < c.problems.size() && i < kShown; ++i)
      std::printf("%s\n", c.problems[i].c_str());
    if (c.problems.size() > kShown) std::printf("... and %zu more\n", c.problems.size() - kShown);
    if (!c.problems.empty()) return 1;
    std::string against;
    for (const auto& f : c.limits_from) against += (against.empty() ? "" : ", ") + f;
    std::printf("%s: fits (%zu steps, %.0f s nominal; checked against %s)\n", profile_.c_str(),
                c.profile->steps.size(), c.profile->nominal_duration_s(),
                against.empty() ? "no table's limits" : against.c_str());
    return 0;
  }

 private:
  std::string profile_, table_config_, sim_config_, station_config_, verify_with_;
};

}  // namespace

std::unique_ptr<Command> add_validate(CLI::App& app) {
  return std::make_unique<ValidateCommand>(app);
}

}  // namespace hilbench::cli
