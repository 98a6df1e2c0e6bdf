// hilbench filter: one column of a CSV through a filter.
#include <cmath>
#include <cstdio>

#include "command.hpp"
#include "hilbench/analysis/filter.hpp"
#include "hilbench/core/csv.hpp"

namespace hilbench::cli {

namespace {

int cmd_filter(const std::string& input, const std::string& column, const std::string& model,
               double sigma, double alpha, double amax, bool smooth, bool no_hold,
               const std::string& output, bool force) {
  refuse_to_overwrite(output, force);
  core::Table t = core::read_csv(input);
  // A run's files stamp time as t_s; a hand-made file may say t.
  const std::string tcol = t.first_of({"t_s", "t"});
  const auto ts = t.values(tcol);
  const auto z = t.values(column);
  for (size_t i = 0; i < ts.size(); ++i)
    if (!std::isfinite(ts[i]) || !std::isfinite(z[i]))
      throw std::runtime_error(input + ":" + std::to_string(t.line_of(i)) + ": " + tcol + " or " +
                               column + " is empty or not a number");
  analysis::FilterParams p;
  p.model = analysis::parse_model(model);
  p.sigma = sigma;
  p.alpha_hz = alpha;
  p.a_max = amax;
  p.hold_mode = !no_hold;
  const auto r = smooth ? analysis::run_smoother(ts, z, p) : analysis::run_filter(ts, z, p);
  t.add_column("filtered", r.x);
  t.add_column("rejected", std::vector<double>(r.rejected.begin(), r.rejected.end()));
  core::write_csv(output, t);
  std::fprintf(stderr,
               "model %s%s: sigma %.6g, alpha %.6g 1/s, a_max %.6g; %zu jump points rejected, %zu "
               "restarts\n",
               model.c_str(),
               smooth                                               ? " + RTS smoother"
               : (p.model == analysis::Model::kCurrent && !no_hold) ? " with hold mode (IMM)"
                                                                    : "",
               r.used.sigma, r.used.alpha_hz, r.used.a_max, r.n_rejected, r.n_restarts);
  for (const auto& n : r.notes) std::fprintf(stderr, "  %s\n", n.c_str());
  return 0;
}

class FilterCommand final : public Command {
 public:
  explicit FilterCommand(CLI::App& app)
      : Command(app, "filter", "Filter one column of a CSV or of a run's mag.csv") {
    auto* in = sub_.add_option("--input", input_, "Input CSV (time in t_s or t, seconds)")
                   ->check(CLI::ExistingFile);
    auto* run = sub_.add_option("--run", run_dir_, "A run folder: filter a column of its mag.csv")
                    ->check(CLI::ExistingDirectory);
    in->excludes(run);
    sub_.add_option("--column", column_, "Column to filter")->required();
    sub_.add_option("--model", model_, "current | singer | ca | cv")
        ->default_val("current")
        ->check(CLI::IsMember({"current", "singer", "ca", "cv"}));
    sub_.add_option("--sigma", sigma_,
                    "Measurement noise std, > 0 (default, or 0: estimated from the data)")
        ->check(finite_non_negative());
    sub_.add_option("--alpha", alpha_,
                    "Maneuver frequency, 1/s, > 0 (default, or 0: 0.3 for current, else 1)")
        ->check(finite_non_negative());
    sub_.add_option(
            "--amax", amax_,
            "Maximum acceleration, unit/s^2, > 0 (default, or 0: 4 x the signal's 99th-percentile "
            "|x''| from a noise-robust estimate, docs/method.md)")
        ->check(finite_non_negative());
    sub_.add_flag("--smooth", smooth_,
                  "Rauch-Tung-Striebel smoother (offline; single current model)");
    sub_.add_flag(
        "--no-hold", no_hold_,
        "current: the paper's single-model filter, without the stationary hold mode (IMM)");
    sub_.add_option("--output", output_, "Output CSV")->required();
    sub_.add_flag("--force", force_, "Replace --output if it exists");
  }
  int run() override {
    if (input_.empty() && run_dir_.empty())
      throw std::runtime_error("give --input CSV or --run DIR");
    return cmd_filter(core::resolve_csv(run_dir_.empty() ? input_ : run_dir_ + "/mag.csv"), column_,
                      model_, sigma_, alpha_, amax_, smooth_, no_hold_, output_, force_);
  }

 private:
  std::string input_, run_dir_, column_, model_ = "current", output_;
  double sigma_ = 0, alpha_ = 0, amax_ = 0;
  bool smooth_ = false, no_hold_ = false, force_ = false;
};

}  // namespace

std::unique_ptr<Command> add_filter(CLI::App& app) {
  return std::make_unique<FilterCommand>(app);
}

}  // namespace hilbench::cli
