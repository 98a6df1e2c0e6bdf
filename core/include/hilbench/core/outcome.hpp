#pragma once
// How a run or a unit ended, in the words every record, page and exit code uses
// (docs/verdicts.md), ranked: a run's outcome is its worst unit's.
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <string_view>

namespace hilbench::core {

/// In rank order. PASS, MARGINAL and FAIL are verdicts on measurements; ERROR (the bench or the
/// analysis could not judge), ABORTED (stopped: a fault, a stop asked) and INTERRUPTED (the
/// process died; found by the next one) say that nothing was judged.
enum class Outcome : uint8_t { kPass, kMarginal, kFail, kError, kAborted, kInterrupted };

inline constexpr std::string_view kOutcomeNames[] = {"PASS",  "MARGINAL", "FAIL",
                                                     "ERROR", "ABORTED",  "INTERRUPTED"};

std::string_view name(Outcome o);
std::string to_string(Outcome o);
/// The outcome of that name; none for any other word.
std::optional<Outcome> parse_outcome(std::string_view s);
/// A stored word read back: one outside the vocabulary is an ERROR, never a pass.
Outcome outcome_or_error(std::string_view s);
std::ostream& operator<<(std::ostream& os, Outcome o);

constexpr Outcome worse(Outcome a, Outcome b) {
  return a > b ? a : b;
}
/// The unit is accepted (the exit code 0): PASS or MARGINAL.
constexpr bool accepted(Outcome o) {
  return o == Outcome::kPass || o == Outcome::kMarginal;
}
/// Measurements judged it (PASS, MARGINAL, FAIL): it counts in a process's statistics.
constexpr bool judged(Outcome o) {
  return o <= Outcome::kFail;
}

}  // namespace hilbench::core
