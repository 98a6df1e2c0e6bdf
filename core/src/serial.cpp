#include "hilbench/core/serial.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>

namespace hilbench::core {

namespace {
std::string errstr() {
  return std::strerror(errno);
}

void make_raw(int fd, unsigned speed) {
  termios t{};
  if (::tcgetattr(fd, &t) < 0) throw SerialError(std::string("tcgetattr: ") + errstr());
  ::cfmakeraw(&t);
  t.c_cflag |= CLOCAL | CREAD;
  t.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | PARENB | CRTSCTS);
  t.c_cflag = (t.c_cflag & ~static_cast<tcflag_t>(CSIZE)) | CS8;
  t.c_cc[VMIN] = 0;
  t.c_cc[VTIME] = 0;
  ::cfsetispeed(&t, speed);
  ::cfsetospeed(&t, speed);
  if (::tcsetattr(fd, TCSANOW, &t) < 0) throw SerialError(std::string("tcsetattr: ") + errstr());
}
}  // namespace

unsigned baud_constant(int baud) {
  switch (baud) {
    case 1200:
      return B1200;
    case 2400:
      return B2400;
    case 4800:
      return B4800;
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 921600:
      return B921600;
    default:
      throw SerialError("unsupported baud rate " + std::to_string(baud));
  }
}

std::string wire_to_host(const std::string& slave_path) {
  return slave_path + " (device to host)";
}
std::string wire_to_device(const std::string& slave_path) {
  return slave_path + " (host to device)";
}

SerialPort::SerialPort(const std::string& path, int baud, core::Clock* clock)
    : path_(path), clock_(clock ? clock : &own_clock_) {
  fd_ = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  struct stat st {};
  if (fd_ >= 0 && ::fstat(fd_, &st) == 0) rdev_ = st.st_rdev;
  if (fd_ < 0) throw SerialError(path + ": cannot open: " + errstr());
  try {
    make_raw(fd_, baud_constant(baud));
  } catch (const SerialError& e) {
    ::close(fd_);
    throw SerialError(path + ": " + e.what());
  }
  rx_ = clock_->wire(wire_to_host(path));
  tx_ = clock_->wire(wire_to_device(path));
  // What waited unread before the port opened is not this port's: a real UART never delivers it.
  if (rx_)
    rx_->attach([this] { ::tcflush(fd_, TCIFLUSH); });
  else
    ::tcflush(fd_, TCIFLUSH);
}

SerialPort::~SerialPort() {
  stop_listening();
  if (fd_ >= 0) ::close(fd_);
}

void SerialPort::stop_listening() noexcept {
  if (rx_) rx_->detach();
  rx_ = nullptr;
}

void SerialPort::set_baud(int baud) {
  make_raw(fd_, baud_constant(baud));
}

size_t SerialPort::read(uint8_t* buf, size_t n, int timeout_ms) {
  return read_until(buf, n, clock_->now_s() + timeout_ms / 1000.0);
}

size_t SerialPort::read_until(uint8_t* buf, size_t n, double deadline_s) {
  pollfd p{fd_, POLLIN, 0};
  const int r = clock_->wait_fds(&p, 1, deadline_s);
  if (r < 0) {
    if (errno == EINTR) return 0;
    throw SerialError(path_ + ": poll: " + errstr());
  }
  if (r == 0) {
    // Silence: is the device still there? A pulled USB adapter's node goes away (udev), and a
    // node that came back belongs to a new device this descriptor no longer reaches.
    struct stat now {};
    if (::stat(path_.c_str(), &now) < 0)
      throw SerialError(path_ + ": device vanished (" + errstr() + ")");
    if (now.st_rdev != rdev_)
      throw SerialError(path_ + ": device vanished (the node now belongs to another device)");
    return 0;
  }
  if (p.revents & (POLLHUP | POLLERR | POLLNVAL))
    if (!(p.revents & POLLIN)) throw SerialError(path_ + ": port closed (device gone)");
  const ssize_t got = ::read(fd_, buf, n);
  if (got < 0) {
    if (errno == EAGAIN || errno == EINTR) return 0;
    throw SerialError(path_ + ": read: " + errstr() + (errno == EIO ? " (device gone)" : ""));
  }
  if (got == 0) throw SerialError(path_ + ": end of file (hang-up: device gone)");
  if (rx_) rx_->received(static_cast<uint64_t>(got));
  return static_cast<size_t>(got);
}

void SerialPort::write(const std::string& bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    auto put = [&]() -> long { return ::write(fd_, bytes.data() + done, bytes.size() - done); };
    const long w = tx_ ? tx_->send(put) : put();
    if (w < 0) {
      if (errno == EAGAIN || errno == EINTR) {
        pollfd p{fd_, POLLOUT, 0};
        ::poll(&p, 1, 100);
        continue;
      }
      throw SerialError(path_ + ": write: " + errstr());
    }
    done += static_cast<size_t>(w);
  }
}

int baud_from_constant(unsigned speed) {
  for (int b : {1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600})
    if (baud_constant(b) == speed) return b;
  return 0;
}

int PtyPair::line_baud() const {
  termios t{};
  if (::tcgetattr(master_, &t) < 0) return 0;  // the slave's settings, as Linux reports them
  return baud_from_constant(static_cast<unsigned>(::cfgetospeed(&t)));
}

std::string PtyPair::as_received(const std::string& bytes, int device_baud) const {
  const int line = line_baud();
  if (line == device_baud || line == 0) return bytes;
  // A UART at the wrong rate samples the wrong bits: about one byte per byte-time of the slower
  // side, none of them the sent ones.
  std::string out;
  const double ratio = static_cast<double>(line) / device_baud;
  double acc = 0;
  for (char c : bytes) {
    acc += ratio;
    while (acc >= 1.0) {
      out += static_cast<char>((static_cast<uint8_t>(c) * 0x6D + 0x3B) | 0x80);
      acc -= 1.0;
    }
  }
  return out;
}

PtyPair::PtyPair(core::Clock* clock, int baud) {
  master_ = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (master_ < 0 || ::grantpt(master_) < 0 || ::unlockpt(master_) < 0)
    throw SerialError(std::string("pseudo-terminal: ") + errstr());
  char name[128];
  if (::ptsname_r(master_, name, sizeof name) != 0)
    throw SerialError(std::string("ptsname: ") + errstr());
  slave_path_ = name;
  const int slave = ::open(name, O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (slave < 0) throw SerialError(slave_path_ + ": " + errstr());
  // Raw from the start: no echo, no CR/LF translation of binary frames. The settings stay with the
  // pty while its master is open, whoever opens the slave next.
  make_raw(slave, baud_constant(baud));
  if (!clock || clock->is_virtual())
    slave_keepalive_ = slave;
  else
    ::close(slave);
  ::fcntl(master_, F_SETFL, ::fcntl(master_, F_GETFL) | O_NONBLOCK);
  if (clock) {
    to_host_ = clock->wire(wire_to_host(slave_path_));
    to_device_ = clock->wire(wire_to_device(slave_path_));
    if (to_host_) to_host_->set_device_output();
    if (to_device_) to_device_->attach();  // the simulator reads its end from the start
  }
}

bool PtyPair::far_end_open() const {
  if (slave_keepalive_ >= 0) return true;
  pollfd p{master_, 0, 0};
  return ::poll(&p, 1, 0) >= 0 && !(p.revents & POLLHUP);
}

size_t PtyPair::read(uint8_t* buf, size_t n) {
  const ssize_t got = ::read(master_, buf, n);
  if (got <= 0) return 0;
  if (to_device_) to_device_->received(static_cast<uint64_t>(got));
  return static_cast<size_t>(got);
}

size_t PtyPair::wait_read(core::Clock& clock, uint8_t* buf, size_t n, double deadline_s) {
  if (far_end_open()) {
    short revents = 0;
    // A hang-up while waiting (the last opener closed) wakes this too.
    clock.wait_fd(master_, POLLIN, deadline_s, &revents);
    if (revents & POLLIN) return read(buf, n);
    if (!(revents & POLLHUP)) return 0;  // the deadline, or an interrupt
  }
  // No one has the slave open: poll(2) would report the hang-up at once, every time. The caller
  // loops (and sees its own stop flag).
  clock.sleep_until_s(std::min(deadline_s, clock.now_s() + 0.01));
  return 0;
}

void PtyPair::write_all(const std::string& bytes, const std::atomic<bool>& keep_going) const {
  size_t done = 0;
  while (done < bytes.size() && keep_going) {
    if (!far_end_open()) return;  // no one listens: the bytes are gone, as on a real line
    auto put = [&]() -> long { return ::write(master_, bytes.data() + done, bytes.size() - done); };
    long w = 0;
    if (to_host_) {
      // Lockstep: the simulator holds the slave open, so "no one listens" is no reader attached
      // (decided with the wire locked: a port that opens meanwhile gets all or none of it).
      const auto sent = to_host_->send_to_reader(put);
      if (!sent) return;
      w = *sent;
    } else {
      w = put();
    }
    if (w > 0)
      done += static_cast<size_t>(w);
    else
      ::usleep(200);  // the line is full: the reader has not caught up
  }
}

PtyPair::~PtyPair() {
  if (to_device_) to_device_->detach();
  if (slave_keepalive_ >= 0) ::close(slave_keepalive_);
  if (master_ >= 0) ::close(master_);
}

UartTx::UartTx(core::Clock& clock, std::string name, int baud, size_t buffer_bytes, Deliver deliver)
    : clock_(clock), deliver_(std::move(deliver)), baud_(baud), buffer_(buffer_bytes) {
  timer_ = std::make_unique<core::Timer>(clock, std::move(name), [this] { fire(); });
}

UartTx::~UartTx() {
  stop();
}

void UartTx::stop() {
  {
    std::lock_guard<std::mutex> g(m_);
    stopped_ = true;  // from here on nothing touches timer_ (rearm_locked)
    q_.clear();
  }
  timer_.reset();  // waits for a delivery in progress
}

bool UartTx::send(const std::string& bytes, double t_s, int tag) {
  std::unique_lock<std::mutex> g(m_);
  if (stopped_) return false;
  if (bytes.empty()) return true;
  const double byte_s = 10.0 / baud_;  // 8N1: start + 8 data + stop bits
  // From when the device meant to send it, even if a busy host ran this late (a wall clock): the
  // line's backlog is the device's, never the host's, and what is already due is delivered at once.
  const double start = std::max(free_at_s_, t_s);
  // What still waits in the buffer at t_s, plus this message.
  const double queued_bytes = (start - t_s) / byte_s;
  if (queued_bytes + static_cast<double>(bytes.size()) > static_cast<double>(buffer_) + 1e-9) {
    dropped_ += bytes.size();
    return false;
  }
  double at = start;
  ++messages_;
  for (size_t i = 0; i < bytes.size(); i += kPieceBytes) {
    const size_t n = std::min(kPieceBytes, bytes.size() - i);
    const double done = at + static_cast<double>(n) * byte_s;
    q_.push_back(
        {at, done, baud_, bytes.substr(i, n), i + n == bytes.size() ? tag : 0, messages_, start});
    at = done;
  }
  free_at_s_ = at;
  rearm_locked();
  return true;
}

// Armed with the lock held, for the queue's first piece: a delivery in progress on another thread
// (two device timers of one lockstep instant) can never arm it for a queue that has changed since.
// Never once stopped: stop() destroys the timer through its unique_ptr, which is null by then,
// while a fire() that began meanwhile still runs (CI's `doctor --sim` SIGSEGV, 2026-12-24).
void UartTx::rearm_locked() {
  if (stopped_) return;
  timer_->arm(q_.empty() ? core::kNever : q_.front().done_s);
}

void UartTx::change_baud(int baud) {
  std::lock_guard<std::mutex> g(m_);
  baud_ = baud;  // the pieces queued keep the rate they were sent at
  free_at_s_ = std::max(free_at_s_, clock_.now_s());
}

void UartTx::drop_unsent() {
  std::lock_guard<std::mutex> g(m_);
  const double now = clock_.now_s();
  double free_at = now;
  std::deque<Piece> keep;
  for (auto& p : q_)
    if (p.message_start_s < now) {  // its message is on the wire: sent to its end
      free_at = std::max(free_at, p.done_s);
      keep.push_back(std::move(p));
    } else {
      dropped_ += p.bytes.size();
    }
  q_ = std::move(keep);
  free_at_s_ = free_at;
  rearm_locked();
}

int UartTx::baud() const {
  std::lock_guard<std::mutex> g(m_);
  return baud_;
}

double UartTx::idle_at_s() const {
  std::lock_guard<std::mutex> g(m_);
  return std::max(free_at_s_, clock_.now_s());
}

uint64_t UartTx::dropped_bytes() const {
  std::lock_guard<std::mutex> g(m_);
  return dropped_;
}

void UartTx::fire() {
  const double now = clock_.now_s();
  std::vector<Piece> due;
  {
    std::lock_guard<std::mutex> g(m_);
    while (!q_.empty() && q_.front().done_s <= now) {
      due.push_back(std::move(q_.front()));
      q_.pop_front();
    }
    rearm_locked();
  }
  for (const auto& p : due) deliver_(p.bytes, p.baud, p.start_s, p.done_tag);
}

SharedLine::SharedLine(core::Clock& clock, int) : clock_(clock), pty_(&clock) {}

SharedLine::~SharedLine() {
  stop();
}

void SharedLine::attach(std::function<void(const uint8_t*, size_t, int)> hear) {
  devices_.push_back(std::move(hear));
}

void SharedLine::start() {
  running_ = true;
  thread_ = core::Thread(clock_, "RS-485 line " + pty_.slave_path(), [this] {
    uint8_t buf[256];
    while (running_) {
      const size_t n = pty_.wait_read(clock_, buf, sizeof buf, core::kNever);
      if (!n) continue;
      const int baud = pty_.line_baud();
      ++host_chunks_;
      for (auto& hear : devices_) hear(buf, n, baud);
    }
  });
}

void SharedLine::stop() {
  running_ = false;
  thread_.join();
}

void SharedLine::transmit(const std::string& bytes, int device_baud, double start_s) {
  std::lock_guard<std::mutex> g(send_m_);
  std::string out = pty_.as_received(bytes, device_baud);
  const uint64_t chunk = host_chunks_.load();
  // Two devices on the pair at once: one began while the other's bytes still occupied it.
  if (start_s < busy_until_s_ - 1e-12 && chunk == last_tx_host_chunk_) {
    ++collisions_;
    for (char& c : out) c = static_cast<char>(static_cast<uint8_t>(c) ^ 0xA5);
  }
  last_tx_host_chunk_ = chunk;
  busy_until_s_ = std::max(busy_until_s_, start_s) +
                  static_cast<double>(bytes.size()) * 10.0 / std::max(1, device_baud);
  pty_.write_all(out, running_);
}

NullModem::NullModem() {
  thread_ = std::thread([this] {
    uint8_t buf[512];
    pollfd p[2] = {{a_.master_fd(), POLLIN, 0}, {b_.master_fd(), POLLIN, 0}};
    while (running_) {
      if (::poll(p, 2, 10) <= 0) continue;
      for (int i = 0; i < 2; ++i) {
        if (!(p[i].revents & POLLIN)) continue;
        const ssize_t n = ::read(p[i].fd, buf, sizeof buf);
        if (n <= 0) continue;
        (i == 0 ? b_ : a_)
            .write_all(std::string(reinterpret_cast<char*>(buf), static_cast<size_t>(n)), running_);
        carried_ += static_cast<uint64_t>(n);
      }
    }
  });
}

NullModem::~NullModem() {
  running_ = false;
  if (thread_.joinable()) thread_.join();
}

}  // namespace hilbench::core
