// The verdict rules (issue 15, point 1; docs/verdicts.md).
#include <gtest/gtest.h>

#include "hilbench/bench/names.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/verdict.hpp"

using namespace hilbench;
using bench::Measurement;

namespace {
bench::Profile profile_with(std::vector<bench::Limit> limits) {
  bench::Profile p;
  p.file = "p.yaml";
  p.limits = std::move(limits);
  return p;
}
bench::Limit high(const std::string& name, double h, double marginal = 0) {
  bench::Limit l;
  l.name = name;
  l.unit = std::string("%");
  l.high = h;
  l.marginal = marginal;
  l.file = std::string("p.yaml");
  l.line = 7;
  return l;
}
// A calibration whose every gate passes, or one whose coverage gate fails as a spin's does.
analysis::Calibration calibration(double coverage) {
  analysis::Calibration c;
  c.method = "truth";
  c.quality = {{"sphere_coverage", coverage, 0.7, ">=", "fraction of 48 cells", coverage >= 0.7},
               {"residual_rms", 0.4, 1.5, "<=", "% of field", true}};
  return c;
}
const std::vector<Measurement> kGood = {
    {"mag_mae_filtered_pct", 0.6, "%"}, {"mag_latency_ms", 3, "ms"}, {"mag_rx_jitter_ms", 1, "ms"}};
}  // namespace

TEST(Verdict, LimitsReadAsAnEngineerWritesThem) {
  EXPECT_EQ(bench::limit_text(std::nullopt, 1.5, "%"), "\u2264 1.5 %");
  EXPECT_EQ(bench::limit_text(0.7, std::nullopt, "fraction"), "\u2265 0.7 fraction");
  EXPECT_EQ(bench::limit_text(-5.0, 50.0, "ms"), "\u22125 \u2026 50 ms");
  EXPECT_EQ(bench::limit_text(3.0, std::nullopt, ""), "\u2265 3");
}

// A spin profile's calibration misses most of the sphere: before, its run said "PASS – all
// measurements within limits".
TEST(Verdict, AFailedCalibrationGateFailsTheRunUnlessInformational) {
  bench::Profile p = profile_with({high("mag_mae_filtered_pct", 1.5)});
  const auto j = bench::judge(kGood, p, calibration(0.67));
  EXPECT_EQ(j.verdict, hilbench::core::Outcome::kFail);
  EXPECT_NE(j.reason.find("calibration gate sphere_coverage failed: 0.67 below 0.7 (truth fit)"),
            std::string::npos)
      << j.reason;
  ASSERT_EQ(j.gates.size(), 2u);
  EXPECT_FALSE(j.gates[0]["pass"].get<bool>());
  p.informational_gates = {"sphere_coverage"};
  const auto info = bench::judge(kGood, p, calibration(0.67));
  EXPECT_EQ(info.verdict, hilbench::core::Outcome::kPass) << info.reason;
  EXPECT_TRUE(info.gates[0]["informational"].get<bool>());
}

TEST(Verdict, MarginalIsItsOwnHeadlineWithTheMargin) {
  const auto j = bench::judge(kGood, profile_with({high("mag_mae_filtered_pct", 0.65, 0.1)}),
                              calibration(0.9));
  EXPECT_EQ(j.verdict, hilbench::core::Outcome::kMarginal);
  EXPECT_EQ(j.reason,
            "within limits, marginal: mag_mae_filtered_pct = 0.6 % (limit \u2264 0.65 %, margin "
            "0.05)");
  EXPECT_EQ(j.measurements[0]["outcome"], "MARGINAL");
  EXPECT_NEAR(j.measurements[0]["margin"].get<double>(), 0.05, 1e-12);
  const auto pass =
      bench::judge(kGood, profile_with({high("mag_mae_filtered_pct", 1.5)}), calibration(0.9));
  EXPECT_EQ(pass.verdict, hilbench::core::Outcome::kPass);
  EXPECT_EQ(pass.reason, "all 3 checked measurements within limits, every calibration gate passed");
}

TEST(Verdict, TimingFirstThenGatesThenMeasurementsAndUnknownLimitsByLine) {
  std::vector<Measurement> ms = kGood;
  ms[0].value = 2.0;
  ms[1].value = -20;  // a broken time base
  const auto j =
      bench::judge(ms, profile_with({high("mag_mae_filtered_pct", 1.5), high("no_such_thing", 1)}),
                   calibration(0.5));
  EXPECT_EQ(j.verdict, hilbench::core::Outcome::kFail);
  EXPECT_EQ(j.reason.rfind("timing: mag_latency_ms = \u221220 ms (limit \u22125 \u2026 50 ms)", 0),
            0u)
      << j.reason;
  const auto gate = j.reason.find("sphere_coverage"), mae = j.reason.find("mag_mae_filtered_pct");
  const auto unknown = j.reason.find("p.yaml:7: limit on unknown measurement 'no_such_thing'");
  EXPECT_LT(gate, mae);
  EXPECT_LT(mae, unknown);
  EXPECT_NE(unknown, std::string::npos) << j.reason;
}

TEST(Verdict, ANonFiniteValueFailsItsLimit) {
  std::vector<Measurement> ms = kGood;
  ms[0].value = NAN;
  const auto j =
      bench::judge(ms, profile_with({high("mag_mae_filtered_pct", 1.5)}), calibration(0.9));
  EXPECT_EQ(j.verdict, hilbench::core::Outcome::kFail);
  EXPECT_EQ(j.measurements[0]["outcome"], "FAIL");
  EXPECT_EQ(j.measurements[2]["description"],
            "spread of receipt times around the sensor's sample grid (timing health)");
}

// Several units on one table: the run's verdict is its worst unit's, over every pair of outcomes
// (issue 36: MARGINAL ranked level with PASS went unseen), and every unit that did not pass is in
// the reason.
TEST(Verdict, TheRunIsItsWorstUnitOverEveryPairOfOutcomes) {
  const std::vector<std::string> order = {"PASS",  "MARGINAL", "FAIL",
                                          "ERROR", "ABORTED",  "INTERRUPTED"};
  using hilbench::core::Outcome;
  const auto outcome = [](const std::string& s) { return hilbench::core::parse_outcome(s); };
  for (const auto& o : order) ASSERT_TRUE(outcome(o)) << o;
  for (size_t i = 0; i < order.size(); ++i)
    for (size_t j = 0; j < order.size(); ++j) {
      const std::vector<hilbench::bench::UnitResult> units = {
          {"SN-A", *outcome(order[i]), order[i] == "PASS" ? "" : "a's reason", "/a", {}},
          {"SN-B", *outcome(order[j]), order[j] == "PASS" ? "" : "b's reason", "/b", {}}};
      const auto r = hilbench::bench::run_results(units, nlohmann::json::object());
      EXPECT_EQ(r["verdict"], order[std::max(i, j)]) << order[i] << " + " << order[j];
      const std::string reason = r["reason"];
      EXPECT_EQ(reason.find("SN-A " + order[i]) != std::string::npos, order[i] != "PASS") << reason;
      EXPECT_EQ(reason.find("SN-B " + order[j]) != std::string::npos, order[j] != "PASS") << reason;
    }
  // A word the vocabulary does not have is never taken for acceptance: read back, it is an ERROR.
  EXPECT_FALSE(outcome("BOGUS"));
  EXPECT_FALSE(outcome("pass"));
  EXPECT_EQ(hilbench::core::outcome_or_error("BOGUS"), Outcome::kError);
  EXPECT_EQ(hilbench::core::outcome_or_error(""), Outcome::kError);
  EXPECT_TRUE(hilbench::core::accepted(Outcome::kMarginal));
  EXPECT_FALSE(hilbench::core::accepted(Outcome::kFail));
}

// Names from devices and operators (issue 31): one rule for every serial, one way to a folder name.
TEST(Names, SerialsWithControlFormatOrSeparatorCharactersAreRefusedAndFoldersNeverClimb) {
  using hilbench::bench::folder_name;
  using hilbench::bench::serial_problem;
  EXPECT_EQ(serial_problem("2300R-00417"), "");
  EXPECT_EQ(serial_problem("<script>pwned=1</script>"), "");  // text, shown as text
  EXPECT_EQ(serial_problem("Prüfling-7"), "");
  EXPECT_NE(serial_problem("SN\x85"
                           "1")
                .find("UTF-8"),
            std::string::npos);  // a lone C1 byte
  EXPECT_NE(serial_problem("SN\xC2\x85"
                           "1")
                .find("U+0085"),
            std::string::npos);  // NEL, Cc
  EXPECT_NE(serial_problem("SN\xE2\x80\xA8"
                           "1")
                .find("U+2028"),
            std::string::npos);  // Zl
  EXPECT_NE(serial_problem("SN\xE2\x80\xAE"
                           "1")
                .find("U+202E"),
            std::string::npos);  // bidi, Cf
  EXPECT_NE(serial_problem("SN\xEF\xBB\xBF"
                           "1")
                .find("U+FEFF"),
            std::string::npos);  // Cf
  EXPECT_NE(serial_problem("SN\t1").find("U+0009"), std::string::npos);
  EXPECT_NE(serial_problem("   ").find("only spaces"), std::string::npos);
  EXPECT_NE(serial_problem("\xE3\x80\x80").find("only spaces"), std::string::npos);  // U+3000
  EXPECT_NE(serial_problem("").find("empty"), std::string::npos);
  EXPECT_NE(serial_problem(std::string(65, 'A')).find("64"), std::string::npos);
  EXPECT_NE(serial_problem("\xC0\xAF").find("UTF-8"), std::string::npos);  // overlong '/'
  EXPECT_EQ(folder_name(".."), "%2E%2E");
  EXPECT_EQ(folder_name("."), "%2E");
  EXPECT_EQ(folder_name("a/../b\\c%"), "a%2F..%2Fb%5Cc%25");
  EXPECT_EQ(folder_name("SN-1"), "SN-1");
  EXPECT_THROW(hilbench::bench::unit_dir_of_manifest("units/../../etc"), std::runtime_error);
  EXPECT_THROW(hilbench::bench::unit_dir_of_manifest("/etc"), std::runtime_error);
  EXPECT_THROW(hilbench::bench::unit_dir_of_manifest("units//x"), std::runtime_error);
  EXPECT_EQ(hilbench::bench::unit_dir_of_manifest("units/SN-1"), "units/SN-1");
  EXPECT_EQ(hilbench::bench::unit_dir_of_manifest("."), ".");
}
