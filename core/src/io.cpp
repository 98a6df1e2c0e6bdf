#include "hilbench/core/io.hpp"
#include "hilbench/core/error.hpp"

#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace hilbench::core {

Error io_error(const std::string& path, const std::string& what) {
  const int e = errno;
  return Error(path + ": " + what + (e ? std::string(" (") + std::strerror(e) + ")" : ""));
}

void require_regular_file(const std::string& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (!ec && std::filesystem::exists(st) && !std::filesystem::is_regular_file(st))
    throw Error(path + ": not a regular file");
}

std::string read_file(const std::string& path) {
  require_regular_file(path);
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) throw io_error(path, "cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw io_error(path, "read failed");
  return ss.str();
}

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

}  // namespace hilbench::core
