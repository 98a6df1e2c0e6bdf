#include "hilbench/core/paths.hpp"

#include <cstdlib>

namespace hilbench::core {

namespace {
std::string env_or(const char* name, const char* fallback) {
  const char* v = std::getenv(name);
  return (v && *v) ? std::string(v) : std::string(fallback);
}
}  // namespace

std::string fixtures_dir() {
  return env_or("HILBENCH_FIXTURES", HILBENCH_FIXTURES_DIR);
}
std::string magnetic_dir() {
  return env_or("HILBENCH_MAGNETIC", HILBENCH_MAGNETIC_DIR);
}
std::string web_dir() {
  return env_or("HILBENCH_WEB", HILBENCH_WEB_DIR);
}

}  // namespace hilbench::core
