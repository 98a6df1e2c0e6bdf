#include "hilbench/app/lock.hpp"
#include "hilbench/core/error.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iterator>

namespace hilbench::app {

namespace fs = std::filesystem;

namespace {

// A file name for a key: its safe characters, then a hash of all of it (two keys that differ
// only in the characters left out stay apart).
std::string file_name_of(const std::string& key) {
  uint64_t h = 1469598103934665603ull;  // FNV-1a: the same name in every build
  std::string safe;
  for (unsigned char c : key) {
    h = (h ^ c) * 1099511628211ull;
    if (safe.size() < 80) safe += std::isalnum(c) || c == '.' || c == '-' ? char(c) : '_';
  }
  char b[24];
  std::snprintf(b, sizeof b, "-%016llx.lock", static_cast<unsigned long long>(h));
  return safe + b;
}

std::string own_command_line() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::string s{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  for (char& c : s)
    if (c == '\0') c = ' ';
  while (!s.empty() && s.back() == ' ') s.pop_back();
  if (s.size() > 200) s = s.substr(0, 200) + "...";
  return s;
}

std::string utc_text() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  ::gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

}  // namespace

std::string lock_dir() {
  if (const char* d = std::getenv("HILBENCH_LOCK_DIR"); d && *d) return d;
  return ::access("/run/lock", W_OK) == 0 ? "/run/lock/hilbench" : "/tmp/hilbench-lock";
}

std::string device_key(const std::string& device) {
  std::error_code ec;
  if (!device.empty() && device[0] == '/') {
    const fs::path p = fs::canonical(device, ec);
    if (!ec) return p.string();
  }
  return device;
}

DeviceLock::DeviceLock(const std::string& key, const std::string& what) {
  const std::string dir = lock_dir();
  std::error_code ec;
  fs::create_directories(dir, ec);
  ::chmod(dir.c_str(), 01777);  // one folder for every user of the bench, like /run/lock itself
  const std::string path = dir + "/" + file_name_of(key);
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0666);
  if (fd_ < 0) throw Error("cannot lock " + what + ": " + path + ": " + std::strerror(errno));
  ::fchmod(fd_, 0666);  // whoever made it, every user of the bench can take it next
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    char b[512] = {0};
    const ssize_t n = ::pread(fd_, b, sizeof b - 1, 0);
    ::close(fd_);
    fd_ = -1;
    if (err != EWOULDBLOCK)
      throw Error("cannot lock " + what + ": " + path + ": " + std::strerror(err));
    std::string holder = n > 0 ? std::string(b, static_cast<size_t>(n)) : "";
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == ' ')) holder.pop_back();
    throw BusyError(what + " is in use by " +
                    (holder.empty() ? std::string("another process") : holder) +
                    ": one program drives a bench at a time (lock " + path + ")");
  }
  const std::string me = "PID " + std::to_string(::getpid()) + " (" + own_command_line() +
                         ") since " + utc_text() + "\n";
  if (::ftruncate(fd_, 0) == 0) {
    [[maybe_unused]] const ssize_t w = ::pwrite(fd_, me.data(), me.size(), 0);
  }
}

DeviceLock::~DeviceLock() {
  if (fd_ >= 0) {
    [[maybe_unused]] const int t = ::ftruncate(fd_, 0);
    ::close(fd_);  // the lock goes with the descriptor
  }
}

}  // namespace hilbench::app
