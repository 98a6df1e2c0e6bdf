#include "hilbench/core/io.hpp"

#include <cerrno>
#include <cstring>

namespace hilbench::core {

std::runtime_error io_error(const std::string& path, const std::string& what) {
  const int e = errno;
  return std::runtime_error(path + ": " + what + (e ? std::string(" (") + std::strerror(e) + ")" : ""));
}

}  // namespace hilbench::core
