#pragma once
// One owner per bench: an exclusive hold on a device (a serial port, a turntable) among the
// processes of this host, taken before anything is opened or sent. flock(2) on a file per device in
// /run/lock/hilbench (HILBENCH_LOCK_DIR overrides), the way serial tools lock their ports: the
// kernel lets go when the holder exits, however it ends, so a crash never leaves a stale lock. The
// file names the holder (PID, command line, since when) for the one refused.
#include <stdexcept>
#include <string>
#include "hilbench/core/error.hpp"

namespace hilbench::app {

class BusyError : public Error {
 public:
  using Error::Error;
};

class DeviceLock {
 public:
  /// Takes the lock for `key` (see device_key), or throws BusyError: "<what> is in use by PID
  /// 4242 (hilbench run ...) since 2026-12-22T13:40:00Z". Other failures (no lock folder) throw
  /// std::runtime_error.
  DeviceLock(const std::string& key, const std::string& what);
  ~DeviceLock();
  DeviceLock(DeviceLock&& o) noexcept : fd_(o.fd_) { o.fd_ = -1; }
  DeviceLock& operator=(DeviceLock&&) = delete;
  DeviceLock(const DeviceLock&) = delete;

 private:
  int fd_ = -1;
};

/// The lock key of a device: a path made canonical (symlinks such as /dev/serial/by-id/...
/// resolved, so two names of one port are one key), anything else as given.
std::string device_key(const std::string& device);

/// Where the lock files are.
std::string lock_dir();

}  // namespace hilbench::app
