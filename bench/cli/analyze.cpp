// hilbench analyze: a run's analysis again from its raw captures.
#include <cstdio>
#include <filesystem>

#include "command.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::cli {

namespace {

class AnalyzeCommand final : public Command {
 public:
  explicit AnalyzeCommand(CLI::App& app)
      : Command(app, "analyze",
                "Recompute a run's analysis from its raw captures (same numbers as the live run); "
                "a run whose process was killed is recovered in place as INTERRUPTED") {
    sub_.add_option("run_dir", dir_, "Run folder")->required()->check(CLI::ExistingDirectory);
    sub_.add_option("--out", out_,
                    "Folder to write (default RUN_DIR/reanalysis; never overwritten)");
    sub_.add_option("--db", db_,
                    "Database (a file or a postgresql:// URI) for a recovered run's record "
                    "(default: the one the run was given)");
  }
  int run() override {
    const auto man = bench::load_json_file((fs::path(dir_) / "manifest.json").string());
    const std::string outcome = man.value("outcome", "");
    if (outcome == "RUNNING") {
      if (!bench::run_was_interrupted(dir_))
        throw Error(dir_ + ": the run is still going (a live hilbench holds it)");
      const auto res = bench::recover_interrupted(dir_, db_);
      std::printf("verdict: INTERRUPTED - %s\nrecovered in place: %s\n",
                  res.value("reason", "").c_str(), fs::absolute(dir_).c_str());
      return 2;
    }
    const auto ended = core::parse_outcome(outcome);
    if (ended == core::Outcome::kInterrupted) {
      std::printf("verdict: INTERRUPTED - %s\n(recovered already; nothing to analyse)\n",
                  man.value("reason", "").c_str());
      return 2;
    }
    const std::string out = out_.empty() ? (fs::path(dir_) / "reanalysis").string() : out_;
    const auto res = bench::reanalyze(dir_, out);
    std::printf("verdict: %s - %s\nreanalysis folder: %s\n",
                res.at("verdict").get<std::string>().c_str(), res.value("reason", "").c_str(),
                fs::absolute(out).c_str());
    report(fs::absolute(out).string());
    if (ended == core::Outcome::kError || ended == core::Outcome::kAborted) {
      // What was logged is analysed again, but the run's own outcome stands.
      std::printf("the run itself ended %s: %s\n", outcome.c_str(),
                  man.value("reason", "").c_str());
      return 2;
    }
    return exit_code(core::outcome_or_error(res.at("verdict").get<std::string>()));
  }

 private:
  std::string dir_, out_, db_;
};

}  // namespace

std::unique_ptr<Command> add_analyze(CLI::App& app) {
  return std::make_unique<AnalyzeCommand>(app);
}

}  // namespace hilbench::cli
