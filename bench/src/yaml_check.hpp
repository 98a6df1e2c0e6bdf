#pragma once
// Checks on a YAML document that name the file and line of what is wrong ("file:line: what"):
// one checker for profiles and station files.
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdio>
#include <set>
#include <string>

#include "hilbench/bench/profile.hpp"

namespace hilbench::bench {

/// Runs a loader: a yaml-cpp error it did not turn into a ProfileError itself (a key that is a
/// list, a value of the wrong kind; found by fuzzing) becomes one with its file and line.
template <typename Load>
auto yaml_errors_named(const std::string& file, Load&& load) -> decltype(load()) {
  try {
    return load();
  } catch (const YAML::Exception& e) {
    throw ProfileError(file + (e.mark.is_null() ? "" : ":" + std::to_string(e.mark.line + 1)) +
                       ": " + e.msg);
  }
}

struct YamlChecker {
  std::string file;
  [[noreturn]] void fail(const YAML::Node& n, const std::string& msg) const {
    throw ProfileError(file + ":" + std::to_string(n.Mark().line + 1) + ": " + msg);
  }
  void keys(const YAML::Node& n, const std::string& where,
            const std::set<std::string>& allowed) const {
    if (!n.IsMap()) fail(n, where + ": expected a mapping");
    for (auto it = n.begin(); it != n.end(); ++it) {
      const std::string k = it->first.as<std::string>();
      if (!allowed.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        fail(it->first, where + ": unknown key '" + k + "' (allowed: " + list + ")");
      }
    }
  }
  /// A finite number (.nan and .inf are refused: nothing here means "never" or "anything").
  double number(const YAML::Node& n, const std::string& what) const {
    if (!n.IsScalar()) fail(n, what + ": expected a number");
    double v = 0;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      fail(n, what + ": expected a number, got '" + n.Scalar() + "'");
    }
    if (!std::isfinite(v)) fail(n, what + ": expected a finite number, got '" + n.Scalar() + "'");
    return v;
  }
  /// A number within [lo, hi] (the message gives the range and the unit's word).
  double within(const YAML::Node& n, const std::string& what, double lo, double hi) const {
    const double v = number(n, what);
    if (v < lo || v > hi)
      fail(n, what + ": " + n.Scalar() + " is outside [" + fmt(lo) + ", " + fmt(hi) + "]");
    return v;
  }
  static std::string fmt(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return b;
  }
  double positive(const YAML::Node& n, const std::string& what) const {
    const double v = number(n, what);
    if (!(v > 0)) fail(n, what + ": must be > 0, got " + n.Scalar());
    return v;
  }
  std::string text(const YAML::Node& n, const std::string& what) const {
    if (!n.IsScalar()) fail(n, what + ": expected a string");
    return n.Scalar();
  }
  const YAML::Node need(const YAML::Node& map, const std::string& key,
                        const std::string& where) const {
    const YAML::Node v = map[key];
    if (!v) fail(map, where + ": missing '" + key + "'");
    return v;
  }
};

}  // namespace hilbench::bench
