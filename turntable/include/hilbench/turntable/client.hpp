#pragma once
// The turntable as the bench sees it: one interface whatever the wire (Modbus TCP now; RTU and CAN
// fill the same interface). Every command is checked against the table's limits before it is sent.
#include <array>
#include <atomic>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/turntable/axis.hpp"
#include "hilbench/turntable/uri.hpp"

namespace hilbench::turntable {

/// A device or link failure, with the device, the register or object and what was said.
class TurntableError : public Error {
 public:
  using Error::Error;
};

/// A command refused before it was sent, because it is beyond a limit.
class LimitError : public Error {
 public:
  using Error::Error;
};

struct AxisState {
  double position_deg = 0;
  double rate_dps = 0;
  double target_deg = 0;
  AxisFlags flags;
  Fault fault = Fault::kNone;
  Mode mode = Mode::kIdle;

  bool in_position() const { return flags.in_position; }
  bool faulted() const { return flags.fault; }
};

struct TableState {
  double controller_time_s = 0;
  TableFlags table;
  std::array<AxisState, kAxes> axes{};
};

class TurntableClient {
 public:
  virtual ~TurntableClient() = default;
  /// Opens the link, identifies the controller, reads its limits, takes remote control and arms the
  /// controller's watchdog (timeout_s of simulated/controller time; 0 leaves it off).
  virtual void connect(double watchdog_timeout_s) = 0;
  /// Opens the link, identifies the controller and reads its limits, and writes nothing: for
  /// `status` beside a run that owns the table (its watchdog, remote mode and commands untouched).
  virtual void observe() = 0;
  virtual const TableLimits& limits() const = 0;
  /// One full poll of the three axes.
  virtual TableState poll() = 0;
  /// Sends a command; throws LimitError (not sent) or TurntableError (sent, failed or refused).
  virtual void command(int axis, const AxisCommand& cmd) = 0;
  /// Keeps the controller's watchdog fed.
  virtual void heartbeat() = 0;
  /// Best effort controlled stop of every axis; never throws (used in teardown).
  virtual void stop_all() noexcept = 0;
  /// Hands the controller back after a clean end: watchdog off, remote mode off, so a run that
  /// ended (even in ERROR) does not leave the table in a watchdog fault for the next one. Best
  /// effort, never throws; a bench that dies without it still trips the watchdog, as it should.
  virtual void release() noexcept {}
  virtual std::string describe() const = 0;
  /// What the device said about an axis's latched fault beyond its code (CAN: the EMCY), or "".
  virtual std::string fault_detail(int /*axis*/) const { return ""; }
};

/// A client for the URI's wire. `clock` is the bench's time base (CAN: waits for replies and
/// heartbeat supervision); null: real time.
std::unique_ptr<TurntableClient> make_turntable_client(const std::string& uri,
                                                       core::Clock* clock = nullptr);
/// The CiA 402 client (can_client.cpp).
std::unique_ptr<TurntableClient> make_can_client(const TurntableUri& uri, core::Clock* clock);

/// Feeds a client's heartbeat every period_s of `clock` time from a thread of its own. A failure
/// is kept (error()) so the run can stop on it.
class Heartbeat {
 public:
  Heartbeat(TurntableClient& client, core::Clock& clock, double period_s);
  ~Heartbeat();
  bool failed() const { return failed_.load(); }
  std::string error() const;

 private:
  TurntableClient& client_;
  std::atomic<bool> running_{true};
  std::atomic<bool> failed_{false};
  mutable std::mutex mutex_;
  std::string error_;
  core::Thread thread_;
};

}  // namespace hilbench::turntable
