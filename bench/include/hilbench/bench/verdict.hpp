#pragma once
// The verdict rules (docs/verdicts.md): measurements against the profile's limits, the best
// calibration's quality gates, timing health first. One place, so results.json, the report, the
// terminal and JUnit say the same thing.
#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <vector>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/core/outcome.hpp"

namespace hilbench::bench {

struct Measurement {
  std::string name;
  double value = 0;
  std::string unit;
};

struct Judgement {
  core::Outcome verdict = core::Outcome::kFail;  // PASS, MARGINAL or FAIL
  std::string reason;
  nlohmann::json measurements;  // [{name, value, unit, description, low?, high?, limit?, margin?,
                                //   outcome}]
  nlohmann::json gates;         // [{name, value, limit, rule, unit, pass, informational}]
  nlohmann::json unmatched;     // [{name, message}]: limits on a measurement the run lacks
  nlohmann::json not_applied;   // [{name, limit, where, why}]: limits for the other kind of run
};

/// Limits on timing health that apply when a profile states none for them (docs/lockstep.md):
/// mag_latency_ms (the delay of the magnetometer's samples against the table's truth) within
/// [-5, 50] ms and mag_rx_jitter_ms (receipt-time spread around the sample grid) at most 10 ms.
std::vector<Limit> default_timing_limits();

/// "≤ 1.5 %", "≥ 0.7", "−5 … 50 ms": a limit as an engineer writes it.
std::string limit_text(const std::optional<double>& low, const std::optional<double>& high,
                       const std::string& unit);

/// What a measurement means, one line (the report's description column); empty for an unknown
/// name.
std::string measurement_description(const std::string& name);

/// The names of the calibration quality gates a profile may mark informational.
const std::vector<std::string>& quality_gate_names();

/// Applies the rules: FAIL when a measurement is outside its limits, a limit names no measurement,
/// or a gate of `best` fails that the profile does not mark informational; else MARGINAL when a
/// measurement is within its marginal band; else PASS. A limit for the other kind of run (its
/// `modes:`) is not applied, and said so.
Judgement judge(const std::vector<Measurement>& ms, const Profile& profile,
                const analysis::Calibration& best, bool simulated = true);

/// Whether a limit applies to a simulated (or a hardware) run: its `modes:` say.
bool limit_applies(const Limit& lim, bool simulated);

/// "file:line: limit on unknown measurement 'x' (did you mean 'y'?)".
std::string unknown_measurement_text(const Limit& lim);

}  // namespace hilbench::bench
