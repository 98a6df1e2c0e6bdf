#pragma once
// Serial lines: a termios port (8N1, raw, no flow control) and the pseudo-terminal pair that the
// simulators serve, so the driver code that runs in CI is the code that opens /dev/ttyUSB0 in the
// lab.
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::core {

class SerialError : public Error {
 public:
  using Error::Error;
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
  /// Nobody reads this port any more (its device was given up on): what arrives no longer holds
  /// a lockstep clock's time, as bytes pile up unread in a real UART's buffer. Call it from the
  /// thread that reads.
  void stop_listening() noexcept;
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
///
/// On a lockstep clock the simulator also holds the slave open, so the master never reads EIO while
/// a driver reopens the port; there "no one listens" is no SerialPort attached to the wire, and
/// what the device sends meanwhile is lost (never left in the kernel's buffers, where a port
/// opened later might or might not find it, depending on the host). On a wall clock (`hilbench sim
/// bench`, where the far end may be any program: gpsd, a terminal) nothing holds the slave: when no
/// one has it open the master sees a hang-up, and what the device sends meanwhile is lost, as on a
/// UART nobody listens to.
class PtyPair {
 public:
  /// `clock`: a lockstep clock counts the bytes each way (null: not counted, slave held open).
  /// `baud`: the line's speed until the far end sets one (a fresh USB serial port's 9600).
  explicit PtyPair(core::Clock* clock = nullptr, int baud = 9600);
  ~PtyPair();
  PtyPair(const PtyPair&) = delete;
  PtyPair& operator=(const PtyPair&) = delete;
  int master_fd() const { return master_; }
  /// Writes all of `bytes` to the master (the simulator's end), waiting while the line is full;
  /// gives up when `keep_going` turns false (the simulator is stopping). Nothing is written while
  /// no one has the slave open (see the class comment).
  void write_all(const std::string& bytes, const std::atomic<bool>& keep_going) const;
  /// Reads what the far end wrote (non-blocking; 0 when there is nothing).
  size_t read(uint8_t* buf, size_t n);
  /// Waits on `clock` until the far end wrote something or deadline_s, then reads it (0: nothing:
  /// the deadline, an interrupt, or 10 ms of the clock's time while no one has the slave open).
  size_t wait_read(core::Clock& clock, uint8_t* buf, size_t n, double deadline_s);
  /// True while some process has the slave open (always, where the simulator holds it itself).
  bool far_end_open() const;
  const std::string& slave_path() const { return slave_path_; }
  /// The baud rate the far end (the driver) has set on the line; 0 if not a standard one.
  int line_baud() const;
  /// `bytes` sent by a device at device_baud as the far end receives them: unchanged when the
  /// rates agree, garbage of about the right length when they do not (a simulated mismatch).
  std::string as_received(const std::string& bytes, int device_baud) const;

 private:
  int master_ = -1;
  int slave_keepalive_ = -1;  // lockstep: keeps the slave side open so the master never reads EIO
  std::string slave_path_;
  core::Wire* to_host_ = nullptr;
  core::Wire* to_device_ = nullptr;
};

/// The transmitting half of a simulated device's UART. What the device sends leaves at the line's
/// baud rate (8N1: 10 bits a byte) once the line is free, and reaches the far end a piece of at
/// most kPieceBytes at a time, each when its last byte would have crossed the wire: a reader never
/// has a byte before it could have arrived, and a long reply arrives in parts, as from a real
/// UART behind a USB adapter. The transmit buffer holds buffer_bytes: a message that does not fit
/// is lost whole (counted), as from a device whose output outruns its line. A baud change queued
/// with change_baud() takes effect when what was queued before it has left (a reply at the old
/// rate, then the new one).
class UartTx {
 public:
  static constexpr size_t kPieceBytes = 16;
  /// Hands one piece to the line: its bytes, the baud rate they were sent at, when the piece began
  /// to leave the device (clock time), and the message's tag when the piece is its last (else 0).
  using Deliver =
      std::function<void(const std::string& bytes, int baud, double start_s, int done_tag)>;
  UartTx(core::Clock& clock, std::string name, int baud, size_t buffer_bytes, Deliver deliver);
  ~UartTx();
  UartTx(const UartTx&) = delete;
  UartTx& operator=(const UartTx&) = delete;
  /// Queues `bytes` to leave at t_s (clock time: when the device sends it, even if the host ran
  /// late) or when the line is free;
  /// false when the buffer has no room (the message is lost). `tag` (not 0) comes back with the
  /// message's last piece: a device counts what it has sent.
  bool send(const std::string& bytes, double t_s, int tag = 0);
  /// Later messages at `baud`, once everything queued so far has left.
  void change_baud(int baud);
  /// Drops the messages that have not begun to leave (a port being reconfigured); one already on
  /// the wire is sent to its end.
  void drop_unsent();
  /// The rate of the last message queued (the device's own setting).
  int baud() const;
  /// Clock time at which everything queued so far has left.
  double idle_at_s() const;
  uint64_t dropped_bytes() const;
  /// Drops what has not yet left, and stops (the device is going away).
  void stop();

 private:
  struct Piece {
    double start_s, done_s;
    int baud;
    std::string bytes;
    int done_tag;
    uint64_t message;  // which send() it came from
    double message_start_s;
  };
  void fire();
  void rearm_locked();
  core::Clock& clock_;
  Deliver deliver_;
  mutable std::mutex m_;
  int baud_;
  size_t buffer_;
  double free_at_s_ = 0;
  std::deque<Piece> q_;
  uint64_t dropped_ = 0;
  uint64_t messages_ = 0;
  bool stopped_ = false;
  std::unique_ptr<core::Timer> timer_;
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
  /// A device's piece that began to leave it at start_s, at its own baud rate: arriving garbled
  /// when another device's transmission still occupied the line then (in simulated time, with no
  /// request from the host between them), or when the rates disagree.
  void transmit(const std::string& bytes, int device_baud, double start_s);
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

}  // namespace hilbench::core
