#pragma once
// The loaders read files: the fuzz input as a file in memory (a memfd), named by /proc/self/fd.
#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <string>

class FuzzFile {
 public:
  FuzzFile(const uint8_t* data, size_t size) {
    fd_ = ::memfd_create("fuzz.yaml", MFD_CLOEXEC);
    if (fd_ < 0 || ::write(fd_, data, size) != static_cast<ssize_t>(size)) std::abort();
    path_ = "/proc/self/fd/" + std::to_string(fd_);
  }
  ~FuzzFile() { ::close(fd_); }
  const std::string& path() const { return path_; }

 private:
  int fd_ = -1;
  std::string path_;
};

// A loader may refuse anything, but only with a ProfileError (its message names file:line); any
// other exception would reach the user as a bare library message: a finding.
#define HILBENCH_FUZZ_LOADER(call)                 \
  try {                                            \
    call;                                          \
  } catch (const hilbench::bench::ProfileError&) { \
  }
