#pragma once
// Production statistics of one measurement over the stored runs: count, yield, first-pass yield
// per unit, mean, sample standard deviation, range and Cpk against its limits; the same per
// station so an outlier station shows.
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilbench/records/store.hpp"

namespace hilbench::records {

struct Summary {
  int64_t n = 0;        // values
  int64_t checked = 0;  // values judged against a limit (PASS, MARGINAL or FAIL)
  int64_t passed = 0;   // PASS or MARGINAL
  int64_t units = 0, units_first_passed = 0;  // units with a checked value; first one passed
  double mean = 0, m2 = 0, min = 0, max = 0;  // Welford's running sums
  std::optional<double> low, high;            // the limits of the latest value
  std::optional<double> sigma() const;        // sample standard deviation (n >= 2)
  std::optional<double> yield() const;
  std::optional<double> first_pass_yield() const;
  /// Against the limits there are: both (min of the two sides) or one; none: empty.
  std::optional<double> cpk() const;
};

struct Stats {
  std::string measurement;
  Summary all;
  std::map<std::string, Summary> stations;
  std::vector<MeasuredValue> values;  // in time order, kept when asked (a control chart)
};

/// Throws std::invalid_argument naming the known measurements when `name` has no stored value.
Stats measurement_stats(Store& store, const std::string& name, const Filter& f,
                        bool keep_values = false);

nlohmann::json to_json(const Stats& s);

}  // namespace hilbench::records
