// hilbench filter: one column of a CSV through a filter.
#include <cmath>
#include <cstdio>

#include "command.hpp"
#include "hilbench/analysis/filter.hpp"
#include "hilbench/analysis/timing.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::cli {

namespace {

struct Options {
  std::string input, column, model = "current", output, timing = "auto";
  double sigma = 0, alpha = 0, amax = 0, rate_hz = 0;
  bool smooth = false, no_hold = false, force = false;
};

int cmd_filter(const Options& o) {
  const std::string &input = o.input, &column = o.column, &model = o.model;
  const bool smooth = o.smooth, no_hold = o.no_hold;
  refuse_to_overwrite(o.output, o.force);
  app::Table t = app::read_csv(input);
  // A run's files stamp time as t_s; a hand-made file may say t.
  const std::string tcol = t.first_of({"t_s", "t"});
  auto ts = t.values(tcol);
  const auto z = t.values(column);
  for (size_t i = 0; i < ts.size(); ++i)
    if (!std::isfinite(ts[i]) || !std::isfinite(z[i]))
      throw Error(input + ":" + std::to_string(t.line_of(i)) + ": " + tcol + " or " + column +
                  " is empty or not a number");
  // Stamps a host took on receipt come in the link's bursts; the filter then runs on the
  // sensor's grid (docs/method.md, "Receipt times").
  const analysis::TimingReport timing = analysis::inspect_timing(ts);
  if (o.timing == "grid" || (o.timing == "auto" && timing.bursty)) {
    const auto g = analysis::regrid(ts, o.rate_hz);
    std::fprintf(stderr,
                 "%s: %s (median interval %.3g ms, mean %.3g ms, %.0f %% of them over 1.5x the "
                 "mean, %zu not increasing): filtered %s\n",
                 tcol.c_str(),
                 timing.bursty ? "the stamps look like receipt times" : "--timing grid",
                 1e3 * timing.median_interval_s, 1e3 * timing.mean_interval_s,
                 100 * timing.share_long, timing.non_increasing, g.note.c_str());
    ts = g.t_s;
    t.add_column("t_grid_s", ts);
  } else if (timing.bursty) {
    std::fprintf(stderr,
                 "hilbench: warning: %s looks like receipt times (median interval %.3g ms, mean "
                 "%.3g ms); filtered as stamped (--timing stamped)\n",
                 tcol.c_str(), 1e3 * timing.median_interval_s, 1e3 * timing.mean_interval_s);
  }
  analysis::FilterParams p;
  p.model = analysis::parse_model(model);
  p.sigma = o.sigma;
  p.alpha_hz = o.alpha;
  p.a_max = o.amax;
  p.hold_mode = !no_hold;
  const auto r = smooth ? analysis::run_smoother(ts, z, p) : analysis::run_filter(ts, z, p);
  t.add_column("filtered", r.x);
  t.add_column("rejected", std::vector<double>(r.rejected.begin(), r.rejected.end()));
  app::write_csv(o.output, t);
  std::fprintf(stderr,
               "model %s%s: sigma %.6g, alpha %.6g 1/s, a_max %.6g; %zu jump points rejected, %zu "
               "restarts\n",
               model.c_str(),
               smooth ? " + RTS smoother"
               : (p.model == analysis::Model::kCurrent && !no_hold)
                   ? " with hold and cruise modes (IMM)"
                   : "",
               r.used.sigma, r.used.alpha_hz, r.used.a_max, r.n_rejected, r.n_restarts);
  for (const auto& n : r.notes) std::fprintf(stderr, "  %s\n", n.c_str());
  return 0;
}

class FilterCommand final : public Command {
 public:
  explicit FilterCommand(CLI::App& app)
      : Command(app, "filter", "Filter one column of a CSV or of a run's mag.csv") {
    auto* in = sub_.add_option("--input", o_.input, "Input CSV (time in t_s or t, seconds)")
                   ->check(CLI::ExistingFile);
    auto* run = sub_.add_option("--run", run_dir_, "A run folder: filter a column of its mag.csv")
                    ->check(CLI::ExistingDirectory);
    in->excludes(run);
    sub_.add_option("--column", o_.column, "Column to filter")->required();
    sub_.add_option("--model", o_.model, "current | singer | ca | cv")
        ->default_val("current")
        ->check(CLI::IsMember({"current", "singer", "ca", "cv"}));
    sub_.add_option("--sigma", o_.sigma,
                    "Measurement noise std, > 0 (default, or 0: estimated from the data)")
        ->check(finite_non_negative());
    sub_.add_option("--alpha", o_.alpha,
                    "Maneuver frequency, 1/s, > 0 (default, or 0: 0.3 for current, else 1)")
        ->check(finite_non_negative());
    sub_.add_option(
            "--amax", o_.amax,
            "Maximum acceleration, unit/s^2, > 0 (default, or 0: 4 x the signal's 99th-percentile "
            "|x''| from a noise-robust estimate, docs/method.md)")
        ->check(finite_non_negative());
    sub_.add_option("--timing", o_.timing,
                    "auto: stamps that look like a host's receipt times (bursts: the median "
                    "interval under 0.6 x the mean, or stamps that do not increase) are put on "
                    "the sensor's grid first (column t_grid_s); grid: always; stamped: never")
        ->default_val("auto")
        ->check(CLI::IsMember({"auto", "grid", "stamped"}));
    sub_.add_option("--rate-hz", o_.rate_hz,
                    "The sensor's sample rate for the grid (default: fitted to the stamps)")
        ->check(finite_non_negative());
    sub_.add_flag("--smooth", o_.smooth,
                  "Rauch-Tung-Striebel smoother (offline; single current model)");
    sub_.add_flag(
        "--no-hold", o_.no_hold,
        "current: the paper's single-model filter, without the hold and cruise modes (IMM)");
    sub_.add_option("--output", o_.output, "Output CSV")->required();
    sub_.add_flag("--force", o_.force, "Replace --output if it exists");
  }
  int run() override {
    if (o_.input.empty() && run_dir_.empty()) throw Error("give --input CSV or --run DIR");
    Options o = o_;
    o.input = app::resolve_csv(run_dir_.empty() ? o_.input : run_dir_ + "/mag.csv");
    return cmd_filter(o);
  }

 private:
  Options o_;
  std::string run_dir_;
};

}  // namespace

std::unique_ptr<Command> add_filter(CLI::App& app) {
  return std::make_unique<FilterCommand>(app);
}

}  // namespace hilbench::cli
