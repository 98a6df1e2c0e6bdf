#include "hilbench/app/paths.hpp"

#include <cstdlib>
#include <filesystem>

namespace hilbench::app {

namespace fs = std::filesystem;

namespace {
std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return (v && *v) ? std::string(v) : fallback;
}

// An installed hilbench (PREFIX/bin/hilbench) keeps its data in PREFIX/share/hilbench; a build
// tree's program has none there and uses the source tree's, as compiled in.
std::string installed_share() {
  static const std::string share = [] {
    std::error_code ec;
    const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
    if (ec) return std::string();
    const fs::path s = exe.parent_path().parent_path() / "share" / "hilbench";
    return fs::exists(s / "profiles" / "acceptance.yaml", ec) ? s.string() : std::string();
  }();
  return share;
}

std::string installed_or(const char* sub, const char* built) {
  const std::string s = installed_share();
  return s.empty() ? std::string(built) : *sub ? s + "/" + sub : s;
}
}  // namespace

std::string fixtures_dir() {
  return env_or("HILBENCH_FIXTURES", installed_or("", HILBENCH_FIXTURES_DIR));
}
std::string magnetic_dir() {
  return env_or("HILBENCH_MAGNETIC", installed_or("magnetic", HILBENCH_MAGNETIC_DIR));
}
std::string web_dir() {
  return env_or("HILBENCH_WEB", installed_or("web", HILBENCH_WEB_DIR));
}

}  // namespace hilbench::app
