#include "hilbench/core/io.hpp"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

namespace hilbench::core {

std::runtime_error io_error(const std::string& path, const std::string& what) {
  const int e = errno;
  return std::runtime_error(path + ": " + what +
                            (e ? std::string(" (") + std::strerror(e) + ")" : ""));
}

std::string read_file(const std::string& path) {
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) throw io_error(path, "cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw io_error(path, "read failed");
  return ss.str();
}

}  // namespace hilbench::core
