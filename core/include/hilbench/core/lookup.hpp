#pragma once
// Tables written once and read both ways: enum names, protocol codes. An enum numbered from 0 gets
// an array in enumerator order (with a static_assert on its size); sparse codes get (key, value)
// pairs.
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

namespace hilbench::core {

namespace detail {
template <class V, class U>
constexpr bool same(const V& v, const U& u) {
  if constexpr (std::is_convertible_v<V, std::string_view>)
    return std::string_view(v) == std::string_view(u);  // names compare as text, not pointers
  else
    return v == u;
}
}  // namespace detail

/// The entry for enumerator e of an array in enumerator order; fallback outside it.
template <class E, class V, size_t N>
constexpr V at(const V (&table)[N], E e, V fallback) {
  const auto i = static_cast<size_t>(e);
  return i < N ? table[i] : fallback;
}

/// The enumerator whose entry is value (the first such), e.g. from its name.
template <class E, class V, size_t N, class U>
constexpr std::optional<E> index_of(const V (&table)[N], const U& value) {
  for (size_t i = 0; i < N; ++i)
    if (detail::same(table[i], value)) return static_cast<E>(i);
  return std::nullopt;
}

/// The value paired with key, or fallback when the table has none.
template <class K, class V, size_t N>
constexpr V lookup(const std::pair<K, V> (&table)[N], K key, V fallback) {
  for (const auto& [k, v] : table)
    if (k == key) return v;
  return fallback;
}

/// For "did you mean": the candidate nearest to name by edit distance, when within a third of
/// name's length; empty when none is that near.
std::string nearest_name(std::string_view name, const std::vector<std::string_view>& candidates);

}  // namespace hilbench::core
