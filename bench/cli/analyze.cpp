// hilbench analyze: a run's analysis again from its raw captures.
#include <cstdio>
#include <filesystem>

#include "command.hpp"
#include "hilbench/bench/runfiles.hpp"

namespace hilbench::cli {

namespace {

class AnalyzeCommand final : public Command {
 public:
  explicit AnalyzeCommand(CLI::App& app)
      : Command(app, "analyze",
                "Recompute a run's analysis from its raw captures (same numbers as the live run)") {
    sub_.add_option("run_dir", dir_, "Run folder")->required()->check(CLI::ExistingDirectory);
    sub_.add_option("--out", out_,
                    "Folder to write (default RUN_DIR/reanalysis; never overwritten)");
  }
  int run() override {
    const std::string out = out_.empty() ? (fs::path(dir_) / "reanalysis").string() : out_;
    const auto res = bench::reanalyze(dir_, out);
    std::printf("verdict: %s - %s\nreanalysis folder: %s\n",
                res.at("verdict").get<std::string>().c_str(), res.value("reason", "").c_str(),
                fs::absolute(out).c_str());
    report(fs::absolute(out).string());
    return res.at("verdict") == "PASS" ? 0 : 1;
  }

 private:
  std::string dir_, out_;
};

}  // namespace

std::unique_ptr<Command> add_analyze(CLI::App& app) {
  return std::make_unique<AnalyzeCommand>(app);
}

}  // namespace hilbench::cli
