// hilbench history: the recorded runs.
#include <cstdio>
#include <filesystem>

#include "command.hpp"
#include "hilbench/bench/records.hpp"

namespace hilbench::cli {

namespace {

class HistoryCommand final : public Command {
 public:
  explicit HistoryCommand(CLI::App& app)
      : Command(app, "history", "List recorded runs, newest first") {
    sub_.add_option("--unit", unit_, "Only this unit's runs");
    sub_.add_option("--db", db_, "Results database")->default_val("runs/hilbench.db");
    sub_.add_option("--limit", limit_, "At most this many runs")->default_val(50);
  }
  int run() override {
    if (!fs::exists(db_))
      throw std::runtime_error(db_ + ": no results database (no run recorded yet)");
    const auto rows = bench::run_history(db_, unit_, limit_);
    std::printf("%-5s %-20s %-14s %-10s %-12s %-11s %-7s %s\n", "id", "start_utc", "unit",
                "station", "profile", "outcome", "failed", "run folder / reason");
    for (const auto& r : rows)
      std::printf("%-5lld %-20s %-14s %-10s %-12s %-11s %3d/%-3d %s%s%s\n",
                  static_cast<long long>(r.id), r.start_utc.c_str(), r.unit.c_str(),
                  r.station.c_str(), r.profile.c_str(), r.outcome.c_str(), r.failed, r.measurements,
                  r.run_dir.c_str(), r.reason.empty() ? "" : " - ", r.reason.c_str());
    if (rows.empty())
      std::printf("(no runs%s)\n", unit_.empty() ? "" : (" of unit " + unit_).c_str());
    return 0;
  }

 private:
  std::string unit_, db_ = "runs/hilbench.db";
  int limit_ = 50;
};

}  // namespace

std::unique_ptr<Command> add_history(CLI::App& app) {
  return std::make_unique<HistoryCommand>(app);
}

}  // namespace hilbench::cli
