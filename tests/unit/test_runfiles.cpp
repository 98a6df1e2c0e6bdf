// The table's truth attitude as the run files give it to the analysis (bench/runfiles).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "hilbench/analysis/metrics.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/bench/runfiles.hpp"

using namespace hilbench::analysis;

// The analysis takes the truth at each sample from the table's polls when it needs it (a long run
// stores none): it must be interpolate_hermite's, bit for bit, walking forward with a hint or
// searching without one, and nothing outside the polls.
TEST(TableTruth, IsInterpolateHermiteAtEachTime) {
  hilbench::app::Table tab{{"t_s", "roll_deg", "pitch_deg", "yaw_deg", "roll_rate_dps",
                            "pitch_rate_dps", "yaw_rate_dps"},
                           {}};
  std::vector<double> tx, ang[3], rate[3];
  for (int j = 0; j < 500; ++j) {
    const double t = 1.0 + j * 0.04;
    double a[3] = {60 * std::sin(M_PI * t), 30 * std::sin(0.5 * t), 5 * t};
    double r[3] = {60 * M_PI * std::cos(M_PI * t), 15 * std::cos(0.5 * t), 5};
    if (j == 200) r[2] = 0;  // a rate read-back that lags: that interval is linear
    tab.rows.push_back({t, a[0], a[1], a[2], r[0], r[1], r[2]});
    tx.push_back(t);
    for (int k = 0; k < 3; ++k) ang[k].push_back(a[k]), rate[k].push_back(r[k]);
  }
  std::vector<double> t;
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(0.5, 21.5);  // before the first poll to after the last
  for (int i = 0; i < 3000; ++i) t.push_back(u(rng));
  t.push_back(tx.front()), t.push_back(tx[200]), t.push_back(tx.back());
  std::sort(t.begin(), t.end());
  std::array<std::vector<double>, 3> want;
  for (int k = 0; k < 3; ++k) want[k] = interpolate_hermite(tx, ang[k], rate[k], t);
  const hilbench::bench::TableTruth truth(tab);
  size_t hint = 0, inside = 0;
  for (size_t i = 0; i < t.size(); ++i) {
    std::array<double, 3> walked{}, searched{};
    const bool ok_walked = truth.angles_at(t[i], walked, &hint);
    const bool ok_searched = truth.angles_at(t[i], searched);
    ASSERT_EQ(ok_walked, std::isfinite(want[0][i])) << "t = " << t[i];
    ASSERT_EQ(ok_searched, ok_walked) << "t = " << t[i];
    if (!ok_walked) continue;
    ++inside;
    for (int k = 0; k < 3; ++k) {
      ASSERT_EQ(walked[k], want[k][i]) << "axis " << k << " t = " << t[i];
      ASSERT_EQ(searched[k], want[k][i]) << "axis " << k << " t = " << t[i];
    }
  }
  EXPECT_GT(inside, 2500u);
  EXPECT_LT(inside, t.size());
  // A poll without an angle would leave a hole in the truth: refused, naming its line.
  tab.rows[7][2] = std::nan("");
  try {
    hilbench::bench::TableTruth holed(tab);
    ADD_FAILURE() << "a table with a hole was taken";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("table.csv:9: pitch_deg"), std::string::npos) << e.what();
  }
}
