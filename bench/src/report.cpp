// The run report without VTK: report.html is written here; the plots come from
// libhilbench_plots.so (plots.cpp), loaded only when there is something to draw and a display to
// draw on, so that no other command loads VTK's 44 libraries.
#include "hilbench/bench/report.hpp"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "hilbench/app/module.hpp"
#include "hilbench/bench/report_page.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

using RenderPlots = void(const std::string& dir, const std::string& root,
                         const nlohmann::json& manifest, std::vector<std::string>& pngs,
                         std::string& error);

using RenderControlChart = void(const nlohmann::json& chart, const std::string& png,
                                std::string& error);

template <class Fn>
Fn* plots_entry(const char* name) {
  void* plots = app::load_module("libhilbench_plots.so", "HILBENCH_PLOTS_MODULE", "the plots");
  return app::module_function<Fn>(plots, name, "the plots");
}

RenderPlots* plots_module() {
  static RenderPlots* fn = plots_entry<RenderPlots>("hilbench_render_plots");
  return fn;
}

// Several units: a report per unit in its folder, and a page with a line per unit.
std::vector<std::string> write_units_report(const fs::path& dir, const nlohmann::json& man,
                                            const nlohmann::json& res) {
  std::vector<std::string> pngs;
  for (const auto& u : man["units"]) {
    const std::string rel = u.value("dir", "");
    if (rel.empty() || !fs::exists(dir / rel / "results.json")) continue;
    for (const auto& p : write_report((dir / rel).string())) pngs.push_back(rel + "/" + p);
  }
  write_units_page(dir, man, res);
  return pngs;
}

}  // namespace

std::vector<std::string> write_report(const std::string& run_dir_s) {
  const fs::path dir(run_dir_s);
  // A unit of a several-unit run (RUN/units/SERIAL): the run's manifest and table are two up.
  const bool unit_dir =
      !fs::exists(dir / "manifest.json") && dir.parent_path().filename() == "units";
  const fs::path root = unit_dir ? dir.parent_path().parent_path() : dir;
  auto man = load_json_file((root / "manifest.json").string());
  const auto res = load_json_file((dir / "results.json").string());
  if (unit_dir) man["unit"] = dir.filename().string();
  if (!unit_dir && man.contains("units") && man["units"].size() > 1)
    return write_units_report(dir, man, res);
  std::vector<std::string> pngs;
  std::string why_no_plots;
  const char* display = std::getenv("DISPLAY");
  if (!display || !*display) {
    why_no_plots =
        "no X display: VTK renders through GLX only; run under xvfb-run (./hilbench does)";
  } else if (app::csv_exists((dir / "mag.csv").string()) && fs::exists(dir / "calibration.json") &&
             app::csv_exists((dir / "filtered.csv").string())) {
    std::string error;
    plots_module()(dir.string(), root.string(), man, pngs, error);
    if (!error.empty()) throw Error(error);
  } else {
    why_no_plots = "the run ended before its analysis: nothing to plot";
  }
  write_report_page(dir, man, res, pngs, why_no_plots);
  return pngs;
}

std::vector<std::string> draw_control_chart(const std::string& png, const ControlChart& c) {
  if (!std::getenv("DISPLAY") || !*std::getenv("DISPLAY"))
    throw Error(
        "--plot: no X display; VTK renders through GLX only: run under xvfb-run, as ./hilbench "
        "does");
  std::vector<std::string> beyond;
  nlohmann::json out = nlohmann::json::array();
  for (size_t i = 0; i < c.values.size(); ++i)
    if (c.sigma > 0 && std::abs(c.values[i] - c.mean) > 3 * c.sigma) {
      out.push_back(i);
      beyond.push_back(i < c.units.size() ? c.units[i] : std::to_string(i + 1));
    }
  nlohmann::json j = {{"measurement", c.measurement},
                      {"title", c.title},
                      {"values", c.values},
                      {"hours", c.hours},
                      {"units", c.units},
                      {"beyond", out},
                      {"mean", c.mean},
                      {"sigma", c.sigma}};
  if (c.low) j["low"] = *c.low;
  if (c.high) j["high"] = *c.high;
  std::string error;
  plots_entry<RenderControlChart>("hilbench_render_control_chart")(j, png, error);
  if (!error.empty()) throw Error(png + ": " + error);
  return beyond;
}

}  // namespace hilbench::bench
