// Where a run's files lie for one unit and for several (bench/layout): the live run, re-analysis
// and recovery place and read them through this alone.
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "hilbench/bench/layout.hpp"

using hilbench::bench::RunLayout;
using hilbench::bench::UnitResult;
using hilbench::core::Outcome;
namespace fs = std::filesystem;

namespace {
UnitResult unit(const std::string& serial, Outcome v, const std::string& why, bool measured) {
  nlohmann::json res = {{"verdict", hilbench::core::name(v)},
                        {"reason", why},
                        {"measurements", nlohmann::json::array()}};
  if (measured) res["measurements"].push_back({{"name", "mae_heading_pct"}, {"value", 0.41}});
  return {serial, v, why, "", res};
}
const nlohmann::json kManifest = {{"unit", "2300R-00917"}, {"station", "bench-3"}, {"seed", 11}};
}  // namespace

// One unit: its files at the top of the run folder, as every tool has read them since the first
// version; its capture never moves once its serial is known; its results are the run's.
TEST(RunLayout, OneUnitKeepsItsFilesAtTheTopAndItsResultsAreTheRuns) {
  const RunLayout one("/runs/r1", 1);
  EXPECT_TRUE(one.one_unit());
  EXPECT_EQ(one.first_capture(0, "hmr2300r"), fs::path("/runs/r1/raw/hmr2300r.bin"));
  EXPECT_EQ(RunLayout::capture_file("hmr2300r"), "raw/hmr2300r.bin");  // as the manifest names it
  EXPECT_EQ(one.unit_capture("2300R-00917", "hmr2300r"), one.first_capture(0, "hmr2300r"));
  EXPECT_EQ(one.unit_dir("2300R-00917"), fs::path("/runs/r1"));
  EXPECT_EQ(one.unit_dir_name("2300R-00917"), ".");
  EXPECT_FALSE(one.unit_results_apart());
  EXPECT_EQ(one.unit_context(kManifest, "2300R-00917"), kManifest);

  const std::vector<UnitResult> fail = {unit("2300R-00917", Outcome::kFail, "mae 2.4 %", true)};
  const auto [verdict, reason] = one.judge(fail, kManifest);
  EXPECT_EQ(verdict, Outcome::kFail);
  EXPECT_EQ(reason, "mae 2.4 %");  // the unit's own words, not "2300R-00917 FAIL: ..."
  const auto res = one.run_results_file(fail, kManifest, verdict, reason);
  EXPECT_EQ(res["measurements"], fail[0].results["measurements"]);  // the analysis itself
  ASSERT_EQ(res["units"].size(), 1u);
  EXPECT_EQ(res["units"][0]["serial"], "2300R-00917");
  EXPECT_EQ(res["units"][0]["verdict"], "FAIL");

  // Not analysed (the run ended early): the summary, under how the run ended.
  const std::vector<UnitResult> stopped = {
      unit("2300R-00917", Outcome::kAborted, "turntable lost", false)};
  const auto ab = one.run_results_file(stopped, kManifest, Outcome::kAborted, "turntable lost");
  EXPECT_EQ(ab["verdict"], "ABORTED");
  EXPECT_EQ(ab["reason"], "turntable lost");
  EXPECT_EQ(ab["station"], "bench-3");
  EXPECT_TRUE(ab["measurements"].empty());
}

// Several units: numbered captures until the serials are known, then each unit in
// units/<folder name>/ with its own results; the run's verdict is the worst, with every reason
// that is not a pass.
TEST(RunLayout, SeveralUnitsEachHaveAFolderAndTheRunIsTheWorst) {
  const RunLayout four("/runs/r2", 4);
  EXPECT_FALSE(four.one_unit());
  EXPECT_EQ(four.first_capture(2, "hmr2300r"), fs::path("/runs/r2/raw/magnetometer-3.bin"));
  EXPECT_EQ(four.unit_dir_name("A/1"), "units/A%2F1");  // a serial is never a path
  EXPECT_EQ(four.unit_dir("A/1"), fs::path("/runs/r2/units/A%2F1"));
  EXPECT_EQ(four.unit_capture("..", "hmr2300r"),
            fs::path("/runs/r2/units/%2E%2E/raw/hmr2300r.bin"));
  EXPECT_TRUE(four.unit_results_apart());
  EXPECT_EQ(four.unit_context(kManifest, "A/1")["unit"], "A/1");

  const std::vector<UnitResult> units = {unit("U1", Outcome::kPass, "within limits", true),
                                         unit("U2", Outcome::kMarginal, "near a limit", true),
                                         unit("U3", Outcome::kFail, "mae 2.4 %", true)};
  const auto [verdict, reason] = four.judge(units, kManifest);
  EXPECT_EQ(verdict, Outcome::kFail);
  EXPECT_EQ(reason, "U2 MARGINAL: near a limit; U3 FAIL: mae 2.4 %");
  const auto res = four.run_results_file(units, kManifest, verdict, reason);
  EXPECT_EQ(res["verdict"], "FAIL");
  EXPECT_EQ(res["reason"], reason);
  EXPECT_TRUE(res["measurements"].empty());  // each unit's are in its own folder
  EXPECT_EQ(res["units"].size(), 3u);
}

TEST(RunLayout, ARunWithoutUnitsIsAnErrorAndAFolderOutsideTheRunIsRefused) {
  const auto [verdict, reason] = RunLayout("/runs/r3", 0).judge({}, kManifest);
  EXPECT_EQ(verdict, Outcome::kError);
  EXPECT_EQ(reason, "no unit was identified");
  EXPECT_EQ(RunLayout::folder_of("/runs/r3", {{"serial", "U1"}}), fs::path("/runs/r3"));
  EXPECT_EQ(RunLayout::folder_of("/runs/r3", {{"dir", "."}}), fs::path("/runs/r3"));
  EXPECT_EQ(RunLayout::folder_of("/runs/r3", {{"dir", "units/U1"}}), fs::path("/runs/r3/units/U1"));
  for (const char* bad : {"../U1", "units/../../etc", "/etc", "units//U1", ""})
    EXPECT_THROW(RunLayout::folder_of("/runs/r3", {{"dir", bad}}), std::runtime_error) << bad;
}
