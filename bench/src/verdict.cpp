// The verdict rules; docs/verdicts.md says them in words.
#include "hilbench/bench/verdict.hpp"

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

const std::vector<std::pair<std::string, std::string>> kDescriptions = {
    {"mag_mae_raw_pct",
     "mean absolute error of the calibrated, unfiltered field per axis against the field the "
     "truth attitude implies, % of |B| (the paper's 2.3661 %)"},
    {"mag_mae_filtered_pct",
     "the same after the Kalman filter (\"current\" model; the paper's 0.5926 %)"},
    {"filter_improvement", "raw MAE divided by filtered MAE"},
    {"field_norm_mae_filtered_pct", "mean absolute error of the filtered |B| against the model's"},
    {"roll_rms_raw_deg", "roll from the field (eq 3) against truth, RMS, before the filter"},
    {"roll_rms_filtered_deg", "roll from the field (eq 3) against truth, RMS, after the filter"},
    {"cal_residual_rms_pct", "RMS residual of the best calibration fit, % of |B|"},
    {"cal_sphere_coverage", "fraction of the 48 equal-area cells of the sphere the samples hit"},
    {"hard_iron_gauss", "magnitude of the fitted hard-iron offset"},
    {"misalignment_max_deg", "largest angle between a sensor axis and the table's"},
    {"mag_rate_hz", "samples per second received from the magnetometer"},
    {"mag_dropped_bytes", "bytes the decoder could not place in a frame (resynchronised)"},
    {"mag_samples", "samples decoded"},
    {"mag_samples_lost", "samples the simulated sensor sent that never arrived"},
    {"filter_rejected", "samples the filter rejected as jump points (innovation gate)"},
    {"filter_nis_mean", "mean normalised innovation squared (about 1 when the model is honest)"},
    {"filter_nees_mean", "mean normalised estimation error squared against truth (about 1)"},
    {"gnss_fixes", "valid GNSS fixes (the site of the reference field)"},
    {"mag_latency_ms", "how much later the magnetometer stamps what the table did (timing health)"},
    {"mag_rx_jitter_ms", "spread of receipt times around the sensor's sample grid (timing health)"},
    {"spin_rate_error_pct",
     "roll spin rate from the field's y-z phase (eqs 4-6) against the table's, % of it, signed; "
     "the worst rate step"},
    {"spin_roll_rms_deg", "roll from the field (eq 3), filtered, against truth during the spins"},
    {"path_pitch_error_deg",
     "flight-path pitch from the receiver's velocity (eq 2) against the simulated path, signed; "
     "the worst fix"},
    {"heading_error_deg",
     "heading from the receiver's velocity (eq 2) against the simulated path, signed; the worst "
     "fix"},
    {"verify_residual_rms_pct",
     "second pass: RMS vector residual of the given calibration against truth, % of |B|"},
    {"verify_norm_error_rms_pct", "second pass: RMS |B| error of the given calibration, % of |B|"},
};

}  // namespace

std::vector<Limit> default_timing_limits() {
  Limit latency{"mag_latency_ms", "ms", -5.0, 50.0, 0, "default", 0};
  Limit jitter{"mag_rx_jitter_ms", "ms", std::nullopt, 10.0, 0, "default", 0};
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
  for (const auto& [n, d] : kDescriptions)
    if (n == name) return d;
  return "";
}

const std::vector<std::string>& quality_gate_names() {
  static const std::vector<std::string> names = {"sphere_coverage",    "residual_rms",
                                                 "radius_vs_expected", "condition",
                                                 "offset_in_range",    "definite"};
  return names;
}

Judgement judge(const std::vector<Measurement>& ms, const Profile& profile,
                const analysis::Calibration& best) {
  std::vector<Limit> limits = profile.limits;
  std::vector<std::string> timing;
  for (const Limit& d : default_timing_limits()) {
    timing.push_back(d.name);
    if (std::none_of(limits.begin(), limits.end(),
                     [&](const Limit& l) { return l.name == d.name; }))
      limits.push_back(d);
  }
  Judgement j;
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
  for (const auto& lim : profile.limits)
    if (std::none_of(ms.begin(), ms.end(),
                     [&](const Measurement& m) { return m.name == lim.name; }))
      fails.push_back(lim.file + ":" + std::to_string(lim.line) +
                      ": limit on unknown measurement '" + lim.name + "'");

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
    j.verdict = "FAIL";
    j.reason = reason;
  } else if (!marginals.empty()) {
    j.verdict = "MARGINAL";
    j.reason = "within limits, marginal: " + joined(marginals);
  } else {
    j.verdict = "PASS";
    const auto checked = std::count_if(j.measurements.begin(), j.measurements.end(),
                                       [](const auto& e) { return e["outcome"] != "UNCHECKED"; });
    j.reason = "all " + std::to_string(checked) +
               " checked measurements within limits, every calibration gate passed";
  }
  return j;
}

}  // namespace hilbench::bench
