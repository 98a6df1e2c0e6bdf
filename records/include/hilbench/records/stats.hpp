#pragma once
// Production statistics of one measurement over the stored runs: count, yield, first-pass yield
// per unit, mean, sample standard deviation, range, and the capability indices a quality engineer
// reads: Cpk from the within spread of an individuals chart (sigma = mean moving range / 1.128)
// and Ppk from the overall sample standard deviation, each only where there are enough values
// (n >= 25) judged against one set of limits. Values judged by different profiles or limits are
// grouped apart, never pooled into one index; the same per station.
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilbench/records/store.hpp"

namespace hilbench::records {

/// Values a capability index needs at least (AIAG SPC manual: 25 subgroups before one is computed).
inline constexpr int64_t kMinCapabilityValues = 25;
/// d2 of a moving range of two: sigma estimated as MR-bar / d2 (individuals chart).
inline constexpr double kD2 = 1.128;

struct Summary {
  int64_t n = 0;        // values
  int64_t checked = 0;  // values judged against a limit (PASS, MARGINAL or FAIL)
  int64_t passed = 0;   // PASS or MARGINAL
  int64_t units = 0, units_first_passed = 0;  // units with a checked value; first one passed
  double mean = 0, m2 = 0, min = 0, max = 0;  // Welford's running sums
  double mr_sum = 0, last = 0;                // moving ranges of consecutive values (time order)
  int64_t mr_n = 0;
  std::optional<double> low, high;      // the limits of the latest value
  int limit_sets = 0;                   // how many (profile, low, high) the values were judged by
  std::optional<double> sigma() const;  // sample standard deviation (n >= 2)
  std::optional<double> sigma_within() const;  // MR-bar / 1.128 (n >= 2)
  std::optional<double> yield() const;
  std::optional<double> first_pass_yield() const;
  /// Against the limits there are (the nearer side), n >= 25, one limit set; else empty, and
  /// capability_note() says why.
  std::optional<double> cpk() const;  // within sigma
  std::optional<double> ppk() const;  // overall sigma
  std::string capability_note() const;
};

/// The values one profile judged against one set of limits.
struct LimitGroup {
  std::string profile;
  std::optional<double> low, high;
  Summary summary;
};

struct Stats {
  std::string measurement;
  Summary all;
  std::map<std::string, Summary> stations;
  std::vector<LimitGroup> groups;     // in the order first seen
  std::vector<MeasuredValue> values;  // in time order, kept when asked (a control chart)
};

/// Throws std::invalid_argument naming the known measurements when `name` has no stored value.
Stats measurement_stats(Store& store, const std::string& name, const Filter& f,
                        bool keep_values = false);

nlohmann::json to_json(const Stats& s);

}  // namespace hilbench::records
