#include "hilbench/core/outcome.hpp"

#include <ostream>

#include "hilbench/core/lookup.hpp"

namespace hilbench::core {

std::string_view name(Outcome o) {
  return at(kOutcomeNames, o, std::string_view("ERROR"));
}

std::string to_string(Outcome o) {
  return std::string(name(o));
}

std::optional<Outcome> parse_outcome(std::string_view s) {
  return index_of<Outcome>(kOutcomeNames, s);
}

Outcome outcome_or_error(std::string_view s) {
  return parse_outcome(s).value_or(Outcome::kError);
}

std::ostream& operator<<(std::ostream& os, Outcome o) {
  return os << name(o);
}

}  // namespace hilbench::core
