#include "hilbench/records/stats.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include "hilbench/core/outcome.hpp"

namespace hilbench::records {

namespace {

// A measurement's outcome: PASS, MARGINAL or FAIL when its limits judged it, else UNCHECKED.
bool is_checked(const std::string& outcome) {
  const auto o = core::parse_outcome(outcome);
  return o && core::judged(*o);
}

// The fold of one value into a summary; `first_of_unit`: this unit's first checked value here.
void add(Summary& s, const MeasuredValue& v, bool first_of_unit) {
  ++s.n;
  if (s.n == 1) s.min = s.max = v.value;
  if (s.n > 1) s.mr_sum += std::abs(v.value - s.last), ++s.mr_n;
  s.last = v.value;
  s.min = std::min(s.min, v.value);
  s.max = std::max(s.max, v.value);
  const double d = v.value - s.mean;
  s.mean += d / static_cast<double>(s.n);
  s.m2 += d * (v.value - s.mean);
  s.low = v.low;
  s.high = v.high;
  if (!is_checked(v.outcome)) return;
  ++s.checked;
  const bool ok = core::parse_outcome(v.outcome) != core::Outcome::kFail;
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
          {"sigma_within", num(s.sigma_within())},
          {"cpk", num(s.cpk())},
          {"ppk", num(s.ppk())},
          {"capability_note", s.capability_note().empty() ? nlohmann::json(nullptr)
                                                          : nlohmann::json(s.capability_note())},
          {"limit_sets", s.limit_sets}};
}

std::string limit_key(const MeasuredValue& v) {
  auto text = [](const std::optional<double>& x) { return x ? std::to_string(*x) : "-"; };
  return v.profile + "|" + text(v.low) + "|" + text(v.high);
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

std::optional<double> Summary::sigma_within() const {
  if (mr_n < 1) return std::nullopt;
  return mr_sum / static_cast<double>(mr_n) / kD2;
}

namespace {
std::optional<double> capability(const Summary& s, const std::optional<double>& sd) {
  if (!s.capability_note().empty() || !sd || *sd <= 0) return std::nullopt;
  double c = INFINITY;
  if (s.high) c = std::min(c, (*s.high - s.mean) / (3 * *sd));
  if (s.low) c = std::min(c, (s.mean - *s.low) / (3 * *sd));
  return c;
}
}  // namespace

std::optional<double> Summary::cpk() const {
  return capability(*this, sigma_within());
}

std::optional<double> Summary::ppk() const {
  return capability(*this, sigma());
}

std::string Summary::capability_note() const {
  if (!low && !high) return "no limit";
  if (limit_sets > 1)
    return "judged against " + std::to_string(limit_sets) +
           " sets of limits (profiles): see each group's";
  if (n < kMinCapabilityValues)
    return "n = " + std::to_string(n) + " < " + std::to_string(kMinCapabilityValues) +
           ": too few values for a capability index";
  if (!(sigma_within().value_or(0) > 0) || !(sigma().value_or(0) > 0)) return "no spread";
  return "";
}

Stats measurement_stats(Store& store, const std::string& name, const Filter& f, bool keep_values) {
  Stats st;
  st.measurement = name;
  std::set<std::string> seen_units;                              // first checked value, overall
  std::map<std::string, std::set<std::string>> seen_by_station;  // and at each station
  std::map<std::string, std::set<std::string>> seen_by_group;
  std::set<std::string> keys;
  std::map<std::string, std::set<std::string>> station_keys;
  std::map<std::string, size_t> group_of;
  store.each_value(name, f, [&](const MeasuredValue& v) {
    const bool checked = is_checked(v.outcome);
    const std::string key = limit_key(v);
    add(st.all, v, checked && seen_units.insert(v.unit).second);
    add(st.stations[v.station], v, checked && seen_by_station[v.station].insert(v.unit).second);
    auto [g, fresh] = group_of.try_emplace(key, st.groups.size());
    if (fresh) st.groups.push_back({v.profile, v.low, v.high, {}});
    add(st.groups[g->second].summary, v, checked && seen_by_group[key].insert(v.unit).second);
    keys.insert(key);
    station_keys[v.station].insert(key);
    if (keep_values) st.values.push_back(v);
  });
  st.all.limit_sets = static_cast<int>(keys.size());
  for (auto& [id, sum] : st.stations) sum.limit_sets = static_cast<int>(station_keys[id].size());
  for (auto& g : st.groups) g.summary.limit_sets = 1;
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
  nlohmann::json groups = nlohmann::json::array();
  for (const auto& g : s.groups) {
    nlohmann::json e = summary_json(g.summary);
    e["profile"] = g.profile;
    groups.push_back(e);
  }
  j["groups"] = groups;
  return j;
}

}  // namespace hilbench::records
