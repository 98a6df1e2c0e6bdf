// The verdict rules; docs/verdicts.md says them in words.
#include "hilbench/bench/verdict.hpp"

#include "hilbench/bench/measurements.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

namespace hilbench::bench {

namespace {

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", v);
  std::string s = b;
  if (!s.empty() && s[0] == '-') s = "\u2212" + s.substr(1);  // a minus sign, not a hyphen
  return s;
}

std::string with_unit(const std::string& text, const std::string& unit) {
  if (unit.empty()) return text;
  return text + (unit == "%" ? " %" : " " + unit);
}

}  // namespace

std::vector<Limit> default_timing_limits() {
  Limit latency, jitter;
  latency.name = "mag_latency_ms", latency.unit = "ms", latency.low = -5.0, latency.high = 50.0;
  jitter.name = "mag_rx_jitter_ms", jitter.unit = "ms", jitter.high = 10.0;
  latency.file = jitter.file = "default";
  return {latency, jitter};
}

std::string limit_text(const std::optional<double>& low, const std::optional<double>& high,
                       const std::string& unit) {
  if (low && high) return with_unit(num(*low) + " \u2026 " + num(*high), unit);
  if (high) return with_unit("\u2264 " + num(*high), unit);
  if (low) return with_unit("\u2265 " + num(*low), unit);
  return "";
}

std::string measurement_description(const std::string& name) {
  const MeasurementInfo* m = find_measurement(name);
  return m ? std::string(m->description) : "";
}

bool limit_applies(const Limit& lim, bool simulated) {
  return simulated ? lim.simulated : lim.hardware;
}

std::string unknown_measurement_text(const Limit& lim) {
  std::string s = lim.file + ":" + std::to_string(lim.line) + ": limit on unknown measurement '" +
                  lim.name + "'";
  if (const std::string near = nearest_measurement(lim.name); !near.empty())
    s += " (did you mean '" + near + "'?)";
  return s;
}

const std::vector<std::string>& quality_gate_names() {
  static const std::vector<std::string> names = {"sphere_coverage",    "residual_rms",
                                                 "radius_vs_expected", "condition",
                                                 "offset_in_range",    "definite"};
  return names;
}

Judgement judge(const std::vector<Measurement>& ms, const Profile& profile,
                const analysis::Calibration& best, bool simulated) {
  std::vector<Limit> limits;
  Judgement j;
  j.not_applied = nlohmann::json::array();
  for (const Limit& lim : profile.limits) {
    if (limit_applies(lim, simulated)) {
      limits.push_back(lim);
    } else {
      j.not_applied.push_back({{"name", lim.name},
                               {"limit", limit_text(lim.low, lim.high, lim.unit)},
                               {"where", lim.file + ":" + std::to_string(lim.line)},
                               {"why", simulated ? "applies to hardware runs only"
                                                 : "applies to simulated runs only"}});
    }
  }
  std::vector<std::string> timing;
  for (const Limit& d : default_timing_limits()) {
    timing.push_back(d.name);
    if (std::none_of(limits.begin(), limits.end(),
                     [&](const Limit& l) { return l.name == d.name; }))
      limits.push_back(d);
  }
  j.measurements = nlohmann::json::array();
  std::vector<std::string> timing_fails, fails, marginals;
  for (const auto& m : ms) {
    nlohmann::json e = {{"name", m.name},
                        {"value", m.value},
                        {"unit", m.unit},
                        {"description", measurement_description(m.name)},
                        {"outcome", "UNCHECKED"}};
    for (const auto& lim : limits) {
      if (lim.name != m.name) continue;
      if (lim.low) e["low"] = *lim.low;
      if (lim.high) e["high"] = *lim.high;
      e["marginal"] = lim.marginal;
      const std::string text = limit_text(lim.low, lim.high, m.unit);
      e["limit"] = text;
      // Margin: how far inside the nearer bound (negative outside), in the measurement's unit.
      double margin = INFINITY;
      if (lim.low) margin = std::min(margin, m.value - *lim.low);
      if (lim.high) margin = std::min(margin, *lim.high - m.value);
      e["margin"] = margin;
      const bool pass = std::isfinite(m.value) && margin >= 0;
      const bool marginal = pass && margin < lim.marginal;
      e["outcome"] = !pass ? "FAIL" : marginal ? "MARGINAL" : "PASS";
      const std::string said = m.name + " = " + with_unit(num(m.value), m.unit) + " (limit " +
                               text + (pass ? ", margin " + num(margin) : "") + ")";
      if (!pass)
        (std::find(timing.begin(), timing.end(), m.name) != timing.end() ? timing_fails : fails)
            .push_back(said);
      else if (marginal)
        marginals.push_back(said);
    }
    j.measurements.push_back(e);
  }
  // A limit on nothing measured: a misspelled name, or one this run cannot produce (validate
  // refuses both before a run; a limits file changed since, or a damaged folder, lands here).
  j.unmatched = nlohmann::json::array();
  for (const auto& lim : limits)
    if (std::none_of(ms.begin(), ms.end(),
                     [&](const Measurement& m) { return m.name == lim.name; })) {
      const std::string why = find_measurement(lim.name)
                                  ? lim.file + ":" + std::to_string(lim.line) + ": limit on '" +
                                        lim.name + "', which this run did not produce"
                                  : unknown_measurement_text(lim);
      fails.push_back(why);
      j.unmatched.push_back({{"name", lim.name}, {"message", why}});
    }

  // The best calibration's gates: a calibration that fails one is not a calibration to trust,
  // whatever the measurements say, unless the profile marks that gate informational.
  j.gates = nlohmann::json::array();
  std::vector<std::string> gate_fails;
  for (const auto& g : best.quality) {
    const bool info =
        std::find(profile.informational_gates.begin(), profile.informational_gates.end(), g.name) !=
        profile.informational_gates.end();
    j.gates.push_back({{"name", g.name},
                       {"value", g.value},
                       {"limit", g.limit},
                       {"rule", g.rule},
                       {"unit", g.unit},
                       {"pass", g.pass},
                       {"informational", info}});
    if (!g.pass && !info)
      gate_fails.push_back("calibration gate " + g.name + " failed: " + num(g.value) + " " +
                           (g.rule == "<=" ? "above" : "below") + " " + num(g.limit) + " (" +
                           best.method + " fit)");
  }

  auto joined = [](const std::vector<std::string>& v) {
    std::string s;
    for (const auto& x : v) s += (s.empty() ? "" : "; ") + x;
    return s;
  };
  std::string reason;
  if (!timing_fails.empty())
    reason = "timing: " + joined(timing_fails) +
             " (the magnetometer's and the table's time bases disagree: the other measurements of "
             "this run are not to be trusted)";
  for (const auto* part : {&gate_fails, &fails})
    if (!part->empty()) reason += (reason.empty() ? "" : "; ") + joined(*part);
  if (!reason.empty()) {
    j.verdict = core::Outcome::kFail;
    j.reason = reason;
  } else if (!marginals.empty()) {
    j.verdict = core::Outcome::kMarginal;
    j.reason = "within limits, marginal: " + joined(marginals);
  } else {
    j.verdict = core::Outcome::kPass;
    const auto checked = std::count_if(j.measurements.begin(), j.measurements.end(),
                                       [](const auto& e) { return e["outcome"] != "UNCHECKED"; });
    j.reason = "all " + std::to_string(checked) +
               " checked measurements within limits, every calibration gate passed";
  }
  return j;
}

}  // namespace hilbench::bench
