#pragma once
// Serial lines: a termios port (8N1, raw, no flow control) and the pseudo-terminal pair that the
// simulators serve, so the driver code that runs in CI is the code that opens /dev/ttyUSB0 in the
// lab.
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/core/clock.hpp"

namespace hilbench::sensors {

class SerialError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class SerialPort {
 public:
  /// Opens `path` raw 8N1 at `baud` (one of the standard termios rates); waits run on `clock`
  /// (the host's monotonic clock when null). Input that waited before the port was opened is
  /// discarded, as a real UART never delivers it. Throws SerialError.
  SerialPort(const std::string& path, int baud, core::Clock* clock = nullptr);
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  /// Reads up to n bytes, waiting until deadline_s of the clock. Returns 0 at the deadline; throws
  /// SerialError when the port has gone (adapter pulled, pty closed).
  size_t read_until(uint8_t* buf, size_t n, double deadline_s);
  /// The same with a timeout in milliseconds of the clock's time.
  size_t read(uint8_t* buf, size_t n, int timeout_ms);
  void write(const std::string& bytes);
  void set_baud(int baud);
  const std::string& path() const { return path_; }
  /// The open descriptor, to wait on several ports at once (core::Clock::wait_fds).
  int fd() const { return fd_; }
  core::Clock& clock() { return *clock_; }

 private:
  std::string path_;
  int fd_ = -1;
  unsigned long rdev_ = 0;  // the device the node named when opened
  core::WallClock own_clock_;
  core::Clock* clock_;
  core::Wire* rx_ = nullptr;  // lockstep accounting of the two directions (null: not counted)
  core::Wire* tx_ = nullptr;
};

/// The names both ends give a pty's two directions on a lockstep clock.
std::string wire_to_host(const std::string& slave_path);
std::string wire_to_device(const std::string& slave_path);

/// A pseudo-terminal pair: the simulator holds the master, the driver opens slave_path().
class PtyPair {
 public:
  /// `clock`: a lockstep clock counts the bytes each way (null: not counted).
  explicit PtyPair(core::Clock* clock = nullptr);
  ~PtyPair();
  PtyPair(const PtyPair&) = delete;
  PtyPair& operator=(const PtyPair&) = delete;
  int master_fd() const { return master_; }
  /// Writes all of `bytes` to the master (the simulator's end), waiting while the line is full;
  /// gives up when `keep_going` turns false (the simulator is stopping).
  void write_all(const std::string& bytes, const std::atomic<bool>& keep_going) const;
  /// Reads what the far end wrote (non-blocking; 0 when there is nothing).
  size_t read(uint8_t* buf, size_t n);
  const std::string& slave_path() const { return slave_path_; }
  /// The baud rate the far end (the driver) has set on the line; 0 if not a standard one.
  int line_baud() const;
  /// `bytes` sent by a device at device_baud as the far end receives them: unchanged when the
  /// rates agree, garbage of about the right length when they do not (a simulated mismatch).
  std::string as_received(const std::string& bytes, int device_baud) const;

 private:
  int master_ = -1;
  int slave_keepalive_ = -1;  // keeps the slave side open so the master never reads EIO
  std::string slave_path_;
  core::Wire* to_host_ = nullptr;
  core::Wire* to_device_ = nullptr;
};

/// A multi-drop line (RS-485) on one pseudo-terminal, shared by several simulated devices: each
/// hears everything the host sends; what two send over each other collides and arrives as
/// garbage, as on a real shared pair.
class SharedLine {
 public:
  explicit SharedLine(core::Clock& clock, int baud);
  ~SharedLine();
  SharedLine(const SharedLine&) = delete;
  SharedLine& operator=(const SharedLine&) = delete;
  const std::string& device_path() const { return pty_.slave_path(); }
  /// A device on the line: told every chunk the host sends, with the line's baud rate as the
  /// host set it.
  void attach(std::function<void(const uint8_t* data, size_t n, int line_baud)> hear);
  void start();
  void stop();
  /// A device sends `bytes` at its own baud rate: arriving garbled when another device's
  /// transmission still occupies the line (in simulated time, with no request from the host
  /// between them), or when the rates disagree.
  void transmit(const std::string& bytes, int device_baud);
  uint64_t collisions() const { return collisions_.load(); }

 private:
  core::Clock& clock_;
  PtyPair pty_;
  std::vector<std::function<void(const uint8_t*, size_t, int)>> devices_;
  std::mutex send_m_;
  double busy_until_s_ = 0;
  // The host's chunks heard so far, and at the last device transmission: a device that answers
  // the host's next request has had the line turned over to it, whatever the simulated time.
  std::atomic<uint64_t> host_chunks_{0};
  uint64_t last_tx_host_chunk_ = ~uint64_t{0};
  std::atomic<bool> running_{false};
  std::atomic<uint64_t> collisions_{0};
  core::Thread thread_;
};

/// A null-modem cable between two pseudo-terminals: what one end writes, the other reads. Lets two
/// programs that each want a serial device path (a Modbus RTU master and slave) talk over real
/// ttys.
class NullModem {
 public:
  NullModem();
  ~NullModem();
  const std::string& path_a() const { return a_.slave_path(); }
  const std::string& path_b() const { return b_.slave_path(); }
  uint64_t bytes_carried() const { return carried_.load(); }

 private:
  PtyPair a_, b_;
  std::atomic<bool> running_{true};
  std::atomic<uint64_t> carried_{0};
  std::thread thread_;
};

/// termios speed constant for a baud rate; throws SerialError for a non-standard rate.
unsigned baud_constant(int baud);
int baud_from_constant(unsigned speed);

/// A serial line's capacity as a transmitting device sees it: baud/10 bytes per second of
/// (simulated) time, and a transmit buffer of buffer_bytes. What does not fit is lost and counted,
/// as in a device whose output outruns its line.
class LineBudget {
 public:
  LineBudget(int baud, size_t buffer_bytes) : baud_(baud), buffer_(buffer_bytes) {}
  /// A new rate resets the UART: whatever waited in its transmit buffer is gone.
  void set_baud(int baud) {
    baud_ = baud;
    free_at_s_ = 0;
  }
  int baud() const { return baud_; }
  /// Queues n bytes at t_s if they fit; false (and counted) if not.
  bool take(size_t n, double t_s);
  uint64_t dropped_bytes() const { return dropped_bytes_; }

 private:
  int baud_;
  size_t buffer_;
  double free_at_s_ = 0;
  uint64_t dropped_bytes_ = 0;
};

}  // namespace hilbench::sensors
