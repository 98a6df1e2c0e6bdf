#include "hilbench/core/lookup.hpp"

#include <algorithm>

namespace hilbench::core {

namespace {
size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diag = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}
}  // namespace

std::string nearest_name(std::string_view name, const std::vector<std::string_view>& candidates) {
  std::string best;
  size_t best_d = name.size() / 3 + 1;
  for (const auto c : candidates) {
    const size_t d = edit_distance(name, c);
    if (d < best_d) best_d = d, best = std::string(c);
  }
  return best;
}

}  // namespace hilbench::core
