#pragma once
// Raw SocketCAN (AF_CAN, CAN_RAW, linux/can.h): classic CAN frames on a named interface, with the
// kernel's error frames (bus-off, error passive, ...) delivered as errors rather than dropped.
#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::turntable::can {

/// A classic CAN 2.0A data frame (11-bit identifier, 0..8 data bytes).
struct Frame {
  uint32_t id = 0;
  uint8_t len = 0;
  std::array<uint8_t, 8> data{};
};

/// "601#4000100000000000" (can-utils' cansend notation), for logs and tests.
std::string to_string(const Frame& f);
/// Parses cansend notation; throws std::invalid_argument naming the text.
Frame parse_frame(const std::string& text);

class CanError : public Error {
 public:
  using Error::Error;
};

/// What receive() found.
struct Received {
  enum class Kind { kFrame, kTimeout, kBusError } kind = Kind::kTimeout;
  Frame frame;
  bool bus_off = false;     // the controller went bus-off (kBusError)
  std::string bus_message;  // what the error frame says (kBusError)
};

/// The names both ends give a bus's two directions on a lockstep clock.
inline std::string wire_to_drives(const std::string& ifname) {
  return "can:" + ifname + " (bench to drives)";
}
inline std::string wire_to_bench(const std::string& ifname) {
  return "can:" + ifname + " (drives to bench)";
}

/// One CAN_RAW socket bound to an interface. Thread-safe for one sender and one receiver.
class Socket {
 public:
  /// Opens and binds; waits run on `clock` (the host's monotonic clock when null). Throws
  /// CanError naming the interface and the system's reason (this kernel has no CAN, no such
  /// interface, interface down).
  explicit Socket(const std::string& ifname, core::Clock* clock = nullptr);
  ~Socket();
  Socket(const Socket&) = delete;
  Socket& operator=(const Socket&) = delete;

  const std::string& interface() const { return ifname_; }
  /// Sends one frame; throws CanError (e.g. ENOBUFS when the bus is saturated, ENETDOWN).
  void send(const Frame& f);
  /// Puts a kernel-style error frame on the bus (error class bits of linux/can/error.h, e.g.
  /// CAN_ERR_BUSOFF): how the simulated bus injects a bus-off on vcan, which has no controller.
  void send_error_frame(uint32_t error_class);
  /// Waits until deadline_s of the clock for a frame or an error frame.
  Received receive_until(double deadline_s);
  /// The same with a timeout in microseconds of the clock's time.
  Received receive(int timeout_us);
  /// Lockstep: counts the frames this socket sends on the wire named `tx` and those it receives
  /// on `rx` (its peer names them the other way round); frames waiting unread are dropped.
  void count_on(const std::string& tx, const std::string& rx);

 private:
  std::string ifname_;
  int fd_ = -1;
  core::WallClock own_clock_;
  core::Clock* clock_;
  core::Wire* tx_ = nullptr;
  core::Wire* rx_ = nullptr;
};

/// Describes the error classes of a kernel error frame (linux/can/error.h), e.g. "bus-off".
std::string describe_error_frame(uint32_t can_id, const std::array<uint8_t, 8>& data,
                                 bool* bus_off);

}  // namespace hilbench::turntable::can
