#include "hilbench/records/stats.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

namespace hilbench::records {

namespace {

bool is_checked(const std::string& outcome) {
  return outcome == "PASS" || outcome == "MARGINAL" || outcome == "FAIL";
}

// The fold of one value into a summary; `first_of_unit`: this unit's first checked value here.
void add(Summary& s, const MeasuredValue& v, bool first_of_unit) {
  ++s.n;
  if (s.n == 1) s.min = s.max = v.value;
  s.min = std::min(s.min, v.value);
  s.max = std::max(s.max, v.value);
  const double d = v.value - s.mean;
  s.mean += d / static_cast<double>(s.n);
  s.m2 += d * (v.value - s.mean);
  s.low = v.low;
  s.high = v.high;
  if (!is_checked(v.outcome)) return;
  ++s.checked;
  const bool ok = v.outcome != "FAIL";
  s.passed += ok;
  if (first_of_unit) ++s.units, s.units_first_passed += ok;
}

nlohmann::json num(const std::optional<double>& v) {
  return v && std::isfinite(*v) ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

nlohmann::json summary_json(const Summary& s) {
  return {{"n", s.n},
          {"checked", s.checked},
          {"yield", num(s.yield())},
          {"first_pass_yield", num(s.first_pass_yield())},
          {"units", s.units},
          {"mean", s.n ? num(s.mean) : nullptr},
          {"sigma", num(s.sigma())},
          {"min", s.n ? num(s.min) : nullptr},
          {"max", s.n ? num(s.max) : nullptr},
          {"low", num(s.low)},
          {"high", num(s.high)},
          {"cpk", num(s.cpk())}};
}

}  // namespace

std::optional<double> Summary::sigma() const {
  if (n < 2) return std::nullopt;
  return std::sqrt(m2 / static_cast<double>(n - 1));
}

std::optional<double> Summary::yield() const {
  if (checked == 0) return std::nullopt;
  return static_cast<double>(passed) / static_cast<double>(checked);
}

std::optional<double> Summary::first_pass_yield() const {
  if (units == 0) return std::nullopt;
  return static_cast<double>(units_first_passed) / static_cast<double>(units);
}

std::optional<double> Summary::cpk() const {
  const auto sd = sigma();
  if (!sd || *sd <= 0 || (!low && !high)) return std::nullopt;
  double c = INFINITY;
  if (high) c = std::min(c, (*high - mean) / (3 * *sd));
  if (low) c = std::min(c, (mean - *low) / (3 * *sd));
  return c;
}

Stats measurement_stats(Store& store, const std::string& name, const Filter& f, bool keep_values) {
  Stats st;
  st.measurement = name;
  std::set<std::string> seen_units;                              // first checked value, overall
  std::map<std::string, std::set<std::string>> seen_by_station;  // and at each station
  store.each_value(name, f, [&](const MeasuredValue& v) {
    const bool checked = is_checked(v.outcome);
    add(st.all, v, checked && seen_units.insert(v.unit).second);
    add(st.stations[v.station], v, checked && seen_by_station[v.station].insert(v.unit).second);
    if (keep_values) st.values.push_back(v);
  });
  if (st.all.n == 0) {
    const auto names = store.measurement_names();
    if (std::find(names.begin(), names.end(), name) == names.end()) {
      std::string known;
      for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
      throw std::invalid_argument(
          "no measurement '" + name + "' in " + store.connection().where() +
          (known.empty() ? " (no measurement stored yet)" : "; known: " + known));
    }
  }
  return st;
}

nlohmann::json to_json(const Stats& s) {
  nlohmann::json j = summary_json(s.all);
  j["measurement"] = s.measurement;
  nlohmann::json stations = nlohmann::json::object();
  for (const auto& [id, sum] : s.stations) stations[id] = summary_json(sum);
  j["stations"] = stations;
  return j;
}

}  // namespace hilbench::records
