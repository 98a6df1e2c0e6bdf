#include "hilbench/turntable/sim.hpp"
#include "hilbench/core/error.hpp"

#include <arpa/inet.h>
#include <modbus/modbus.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <set>
#include <stdexcept>
#include <vector>

namespace hilbench::turntable {

using namespace regs;

TableLimits default_table_limits() {
  TableLimits l;
  l[0] = AxisLimits{-180, 180, true, 300, 600};  // inner/roll: slip ring
  l[1] = AxisLimits{-90, 90, false, 200, 400};   // middle/pitch
  l[2] = AxisLimits{-180, 180, true, 200, 400};  // outer/yaw: slip ring
  return l;
}

SimulatedTable::SimulatedTable(const TableLimits& limits, core::Clock& clock)
    : limits_(limits),
      clock_(clock),
      axes_{AxisDynamics(limits[0]), AxisDynamics(limits[1]), AxisDynamics(limits[2])} {}

void SimulatedTable::advance_locked(double t_s) {
  for (auto& a : axes_) a.advance(t_s);
}

std::array<double, kAxes> SimulatedTable::attitude_deg(double t_s) {
  std::lock_guard<std::mutex> g(mutex_);
  advance_locked(t_s);
  return {axes_[0].position_deg(), axes_[1].position_deg(), axes_[2].position_deg()};
}

namespace {

int32_t mdeg(double deg) {
  return static_cast<int32_t>(std::lround(deg * 1000.0));
}

struct MappingDeleter {
  void operator()(modbus_mapping_t* m) const { modbus_mapping_free(m); }
};
struct CtxDeleter {
  void operator()(modbus_t* c) const { modbus_free(c); }
};

// nullopt: a command value the map does not define.
std::optional<AxisCommand> decode_axis_command(const uint16_t* h) {
  const auto command = decode_command(h[kCmdCommand]);
  if (!command) return std::nullopt;
  AxisCommand c;
  c.command = *command;
  c.target_deg = get_i32(h + kCmdTarget) / 1000.0;
  c.rate_dps = get_i32(h + kCmdRate) / 1000.0;
  c.accel_dps2 = get_i32(h + kCmdAccel) / 1000.0;
  c.amplitude_deg = get_i32(h + kCmdAmplitude) / 1000.0;
  c.frequency_hz = get_i32(h + kCmdFrequency) / 1000.0;
  c.phase_deg = get_i32(h + kCmdPhase) / 1000.0;
  return c;
}

// The controller's state between requests (not part of the table's physics).
struct ControllerState {
  double last_heartbeat_s = 0;
  bool watchdog_tripped = false;
  int owner = -1;  // the connection that holds control (REGISTERS.md, "Ownership"), -1: none
};

void refresh_inputs(modbus_mapping_t* map, SimulatedTable::Access& acc, double now_s,
                    const ControllerState& cs) {
  uint16_t* in = map->tab_input_registers;
  in[kInMagic] = kMagic;
  in[kInVersion] = kMapVersion;
  const auto ms = static_cast<uint32_t>(now_s * 1000.0);
  in[kInControllerTimeMs] = static_cast<uint16_t>(ms >> 16);
  in[kInControllerTimeMs + 1] = static_cast<uint16_t>(ms & 0xFFFF);
  uint16_t gs = 0;
  if (map->tab_registers[kHoldRemote]) gs |= kGsRemote;
  if (cs.watchdog_tripped) gs |= kGsWatchdogTripped;
  if (cs.owner >= 0) gs |= kGsOwned;
  in[kInGlobalStatus] = gs;
  in[kInPollWatchdogMs] = map->tab_registers[kHoldWatchdogTimeoutMs];
  in[kInPollTimeMs] = in[kInControllerTimeMs];
  in[kInPollTimeMs + 1] = in[kInControllerTimeMs + 1];
  in[kInPollGlobal] = gs;
  for (int a = 0; a < kAxes; ++a) {
    const AxisDynamics& ax = acc.axis(a);
    uint16_t* r = in + kInAxisBase + a * kInAxisStride;
    r[kInStatus] = encode(ax.flags());
    r[kInFault] = encode(ax.fault());
    r[kInMode] = encode(ax.mode());
    put_i32(r + kInPosition, mdeg(ax.position_deg()));
    put_i32(r + kInRate, mdeg(ax.rate_dps()));
    put_i32(r + kInTarget, mdeg(ax.target_deg()));
    const AxisLimits& l = ax.limits();
    uint16_t* lim = in + kInLimitBase + a * kInLimitStride;
    put_i32(lim + kLimMinPos, mdeg(l.min_deg));
    put_i32(lim + kLimMaxPos, mdeg(l.max_deg));
    put_i32(lim + kLimMaxRate, mdeg(l.max_rate_dps));
    put_i32(lim + kLimMaxAccel, mdeg(l.max_accel_dps2));
    lim[kLimContinuous] = l.continuous ? 1 : 0;
  }
}

// The holding registers a write request would leave (applied to a copy), or false if it is no
// write.
bool written_range(const uint8_t* q, int hl, int len, int& addr, std::vector<uint16_t>& values) {
  const int fn = q[hl];
  addr = (q[hl + 1] << 8) | q[hl + 2];
  values.clear();
  if (fn == MODBUS_FC_WRITE_SINGLE_REGISTER && len >= hl + 5) {
    values.push_back(static_cast<uint16_t>((q[hl + 3] << 8) | q[hl + 4]));
    return true;
  }
  if (fn == MODBUS_FC_WRITE_MULTIPLE_REGISTERS && len >= hl + 6) {
    const int count = (q[hl + 3] << 8) | q[hl + 4];
    if (len < hl + 6 + 2 * count) return false;
    for (int i = 0; i < count; ++i)
      values.push_back(static_cast<uint16_t>((q[hl + 6 + 2 * i] << 8) | q[hl + 7 + 2 * i]));
    return true;
  }
  return false;
}

}  // namespace

// The controller's Modbus side, whatever the transport: one request in, one reply out.
struct ModbusTableServer::Controller {
  SimulatedTable& table;
  ServerFaults& faults;
  std::unique_ptr<modbus_mapping_t, MappingDeleter> map{modbus_mapping_new(
      0, 0, kHoldAxisBase + kAxes * kHoldAxisStride, kInLimitBase + kAxes * kInLimitStride)};
  ControllerState cs;
  std::vector<uint16_t> values;

  Controller(SimulatedTable& t, ServerFaults& f) : table(t), faults(f) {
    if (!map) throw Error("simulated turntable: cannot allocate the register map");
    cs.last_heartbeat_s = table.clock().now_s();
  }

  // When the watchdog trips if no heartbeat comes first (never when it is off or tripped).
  double watchdog_deadline_s() const {
    const double timeout_s = map->tab_registers[kHoldWatchdogTimeoutMs] / 1000.0;
    if (timeout_s <= 0 || cs.watchdog_tripped) return core::kNever;
    return std::nextafter(cs.last_heartbeat_s + timeout_s, core::kNever);
  }

  // Watchdog (in controller time) and fault injection; called between requests.
  void tick() {
    SimulatedTable::Access acc(table);
    const double now = table.clock().now_s();
    const double timeout_s = map->tab_registers[kHoldWatchdogTimeoutMs] / 1000.0;
    if (timeout_s > 0 && !cs.watchdog_tripped && now - cs.last_heartbeat_s > timeout_s) {
      cs.watchdog_tripped = true;
      cs.owner = -1;  // its owner fell silent: control is free again
      for (int a = 0; a < kAxes; ++a) acc.axis(a).fault_stop(Fault::kWatchdog);
    }
    const int stuck = faults.stuck_axis.load();
    for (int a = 0; a < kAxes; ++a) acc.axis(a).inject_stuck(a == stuck);
    if (const int a = faults.fault_axis.exchange(-1); a >= 0 && a < kAxes)
      acc.axis(a).fault_stop(static_cast<Fault>(faults.fault_code.load()));
  }

  // A connection gone: what it owned is free (the watchdog, if armed, stops the table).
  void disconnected(int conn) {
    if (cs.owner == conn) cs.owner = -1;
  }

  // While another connection owns the controller a write may only stop axes: every register it
  // writes lies in the axis command blocks and each command it writes is stop or emergency stop.
  bool only_stops(int addr, int end) const {
    if (addr < kHoldAxisBase) return false;
    bool any = false;
    for (int a = 0; a < kAxes; ++a) {
      const int base = kHoldAxisBase + a * kHoldAxisStride;
      if (end <= base || addr >= base + kHoldAxisStride) continue;
      if (!(addr <= base + kCmdCommand && end > base + kCmdCommand)) return false;
      const auto c = decode_command(values[base + kCmdCommand - addr]);
      if (!c || (*c != Command::kStop && *c != Command::kEmergencyStop)) return false;
      any = true;
    }
    return any;
  }

  void handle(modbus_t* ctx, const uint8_t* query, int len, int conn) {
    if (const int ex = faults.exception_code.load(); ex != 0) {
      modbus_reply_exception(ctx, query, static_cast<unsigned>(ex));
      return;
    }
    const int hl = modbus_get_header_length(ctx);
    // The map's function codes only (REGISTERS.md): no coils, no mask or read/write of the command
    // registers behind the command check's back.
    switch (query[hl]) {
      case MODBUS_FC_READ_HOLDING_REGISTERS:
      case MODBUS_FC_READ_INPUT_REGISTERS:
      case MODBUS_FC_WRITE_SINGLE_REGISTER:
      case MODBUS_FC_WRITE_MULTIPLE_REGISTERS:
        break;
      default:
        modbus_reply_exception(ctx, query, MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
        return;
    }
    SimulatedTable::Access acc(table);
    const double now = table.clock().now_s();
    int addr = 0;
    int exception = 0;
    std::vector<std::pair<int, AxisCommand>> to_apply;
    if (written_range(query, hl, len, addr, values)) {
      const int end = addr + static_cast<int>(values.size());
      if (cs.owner >= 0 && cs.owner != conn && !only_stops(addr, end)) {
        modbus_reply_exception(ctx, query, kExceptionBusy);  // changes nothing
        return;
      }
      if (addr <= kHoldRemote && end > kHoldRemote)
        cs.owner = values[kHoldRemote - addr] != 0 ? conn : -1;
      if (addr <= kHoldHeartbeat && end > kHoldHeartbeat) {
        cs.last_heartbeat_s = now;
        cs.watchdog_tripped = false;  // the link is back; the axes stay faulted until reset
      }
      for (int a = 0; a < kAxes; ++a) {
        const int base = kHoldAxisBase + a * kHoldAxisStride;
        if (!(addr <= base + kCmdCommand && end > base + kCmdCommand)) continue;
        // The axis's holding block as this request would leave it.
        uint16_t h[kCmdCount];
        std::memcpy(h, map->tab_registers + base, sizeof h);
        for (int r = std::max(addr, base); r < std::min(end, base + kCmdCount); ++r)
          h[r - base] = values[r - addr];
        const auto decoded = decode_axis_command(h);
        if (!decoded) {  // no such command in the map
          exception = MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE;
          continue;
        }
        const AxisCommand& cmd = *decoded;
        const bool motion = cmd.command == Command::kMove || cmd.command == Command::kRate ||
                            cmd.command == Command::kSine || cmd.command == Command::kHome;
        const bool remote = (addr <= kHoldRemote && end > kHoldRemote)
                                ? values[kHoldRemote - addr] != 0
                                : map->tab_registers[kHoldRemote] != 0;
        if (motion && !remote) {
          exception = MODBUS_EXCEPTION_SLAVE_OR_SERVER_FAILURE;  // local mode: bus motion refused
        } else if (cmd.command != Command::kNone) {
          // Validate before anything is written: a refused command changes nothing.
          AxisDynamics probe = acc.axis(a);
          if (probe.apply(cmd, now, a))
            exception = MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE;
          else
            to_apply.emplace_back(a, cmd);
        }
      }
    }
    if (exception) {
      modbus_reply_exception(ctx, query, static_cast<unsigned>(exception));
      return;
    }
    for (auto& [a, cmd] : to_apply) acc.axis(a).apply(cmd, now, a);
    refresh_inputs(map.get(), acc, now, cs);
    modbus_reply(ctx, query, len, map.get());
    // A command register reads back 0 once taken, so a repeated write is a new command.
    for (auto& [a, cmd] : to_apply)
      map->tab_registers[kHoldAxisBase + a * kHoldAxisStride + kCmdCommand] = 0;
  }
};

ModbusTableServer::ModbusTableServer(SimulatedTable& table, std::string host, int port)
    : table_(table) {
  listen_.scheme = "modbus-tcp";
  listen_.host = std::move(host);
  listen_.port = port;
}

ModbusTableServer::ModbusTableServer(SimulatedTable& table, const TurntableUri& listen)
    : table_(table), listen_(listen) {}

ModbusTableServer::~ModbusTableServer() {
  stop();
}

std::string ModbusTableServer::uri() const {
  if (listen_.rtu())
    return "modbus-rtu://" + listen_.device + "?baud=" + std::to_string(listen_.baud) +
           "&parity=" + std::string(1, listen_.parity) + "&unit=" + std::to_string(listen_.unit);
  return "modbus-tcp://" + listen_.host + ":" + std::to_string(listen_.port) +
         "?unit=" + std::to_string(listen_.unit);
}

void ModbusTableServer::start() {
  controller_ = std::make_unique<Controller>(table_, faults_);
  if (listen_.rtu()) {
    rtu_ = modbus_new_rtu(listen_.device.c_str(), listen_.baud, listen_.parity, 8, 1);
    if (!rtu_ || modbus_set_slave(rtu_, listen_.unit) < 0 || modbus_connect(rtu_) < 0)
      throw Error("simulated turntable: cannot open " + listen_.device + ": " +
                  modbus_strerror(errno));
    modbus_set_indication_timeout(rtu_, 0, 5000);  // wall time; the watchdog is checked this often
    running_ = true;
    thread_ =
        core::Thread(table_.clock(), "turntable simulator (Modbus RTU)", [this] { serve_rtu(); });
    return;
  }
  // Bind ourselves so port 0 can pick a free port; libmodbus serves the accepted sockets.
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
  if (listen_fd_ < 0) throw Error(std::string("socket: ") + std::strerror(errno));
  int yes = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(listen_.port));
  if (::inet_pton(AF_INET, listen_.host.c_str(), &addr.sin_addr) != 1)
    throw Error("simulated turntable: bad listen address " + listen_.host);
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0 ||
      ::listen(listen_fd_, 4) < 0) {
    const std::string err = std::strerror(errno);
    ::close(listen_fd_);
    listen_fd_ = -1;
    throw Error("simulated turntable: cannot listen on " + listen_.host + ":" +
                std::to_string(listen_.port) + ": " + err);
  }
  socklen_t alen = sizeof addr;
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &alen);
  listen_.port = ntohs(addr.sin_port);
  running_ = true;
  thread_ = core::Thread(table_.clock(), "turntable simulator", [this] { serve_tcp(); });
}

void ModbusTableServer::stop() {
  if (!running_.exchange(false)) return;
  thread_.join();
  if (listen_fd_ >= 0) ::close(listen_fd_);
  listen_fd_ = -1;
  if (rtu_) {
    modbus_close(rtu_);
    modbus_free(rtu_);
    rtu_ = nullptr;
  }
}

void ModbusTableServer::serve_rtu() {
  std::vector<uint8_t> query(MODBUS_RTU_MAX_ADU_LENGTH);
  while (running_) {
    controller_->tick();
    const int len = modbus_receive(rtu_, query.data());
    if (len <= 0) {  // timeout, a frame for another unit, or a bad CRC (libmodbus flushes it)
      continue;
    }
    if (faults_.silent) continue;
    serve_frame(rtu_, query.data(), len, 0);  // one line, one master
  }
}

// Each client's bytes are gathered on their own until a whole MBAP frame is there (its length is in
// its header), so a client that sends slowly never holds up another (libmodbus's receive would
// wait on the slow one). A frame left incomplete for kPartialFrameTimeout_s drops that client.
namespace {
constexpr double kPartialFrameTimeout_s = 2.0;
struct TcpClient {
  int id = 0;  // never reused, unlike the socket's descriptor
  std::vector<uint8_t> buf;
  double partial_since_s = 0;
};

// The length of the Modbus TCP frame at the start of buf: 0 while incomplete, -1 when it is no
// frame at all (wrong protocol, impossible length: there is no way to find the next one).
long mbap_frame_bytes(const std::vector<uint8_t>& buf) {
  if (buf.size() < 7) return 0;
  const long frame = 6 + ((buf[4] << 8) | buf[5]);
  if (frame < 8 || frame > MODBUS_TCP_MAX_ADU_LENGTH || buf[2] || buf[3]) return -1;
  return static_cast<long>(buf.size()) >= frame ? frame : 0;
}

// Whether the PDU (function code onwards, no checksum) is as long as its function code implies and
// its register count one the protocol allows. libmodbus's reply reads as many registers as the
// request declares (a short frame must never reach it), and answers a count out of range only after
// sleeping its response timeout (0.5 s in which no other client would be served and the watchdog
// not ticked).
bool request_fits(const uint8_t* pdu, long pdu_bytes) {
  switch (pdu[0]) {
    case MODBUS_FC_READ_HOLDING_REGISTERS:
    case MODBUS_FC_READ_INPUT_REGISTERS: {
      if (pdu_bytes != 5) return false;
      const long count = (pdu[3] << 8) | pdu[4];
      return count >= 1 && count <= MODBUS_MAX_READ_REGISTERS;
    }
    case MODBUS_FC_WRITE_SINGLE_REGISTER:
      return pdu_bytes == 5;
    case MODBUS_FC_WRITE_MULTIPLE_REGISTERS: {
      if (pdu_bytes < 6) return false;
      const long count = (pdu[3] << 8) | pdu[4];
      return count >= 1 && count <= MODBUS_MAX_WRITE_REGISTERS && pdu[5] == 2 * count &&
             pdu_bytes == 6 + 2 * count;
    }
    default:
      return true;  // refused by its code alone (no data read)
  }
}
}  // namespace

void ModbusTableServer::serve_frame(modbus_t* ctx, const uint8_t* frame, long bytes, int conn) {
  ++requests_;
  // Modbus TCP: a 7-byte MBAP header; RTU: the unit address before, a 2-byte CRC after.
  const int header = modbus_get_header_length(ctx);
  const long checksum = ctx == rtu_ ? 2 : 0;
  if (bytes < header + 1 + checksum || !request_fits(frame + header, bytes - header - checksum)) {
    modbus_reply_exception(ctx, frame, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE);
    return;
  }
  controller_->handle(ctx, frame, static_cast<int>(bytes), conn);
}

std::vector<uint8_t> ModbusTableServer::answer(const std::vector<uint8_t>& frame) {
  if (!controller_) controller_ = std::make_unique<Controller>(table_, faults_);
  const long bytes = mbap_frame_bytes(frame);
  if (bytes <= 0 || bytes != static_cast<long>(frame.size())) return {};
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM, 0, sv) != 0) return {};
  std::unique_ptr<modbus_t, CtxDeleter> ctx(modbus_new_tcp("127.0.0.1", 502));
  modbus_set_socket(ctx.get(), sv[0]);
  controller_->tick();
  serve_frame(ctx.get(), frame.data(), static_cast<long>(frame.size()), 0);
  std::vector<uint8_t> reply(MODBUS_TCP_MAX_ADU_LENGTH);
  const ssize_t n = ::recv(sv[1], reply.data(), reply.size(), MSG_DONTWAIT);
  reply.resize(n > 0 ? static_cast<size_t>(n) : 0);
  ::close(sv[0]);
  ::close(sv[1]);
  return reply;
}

void ModbusTableServer::serve_tcp() {
  std::unique_ptr<modbus_t, CtxDeleter> ctx(modbus_new_tcp(listen_.host.c_str(), listen_.port));
  if (!ctx) return;
  std::map<int, TcpClient> clients;
  int connections = 0;
  core::Clock& clock = table_.clock();
  std::vector<pollfd> fds;
  uint8_t chunk[MODBUS_TCP_MAX_ADU_LENGTH];
  while (running_) {
    fds.assign(1, pollfd{listen_fd_, POLLIN, 0});
    // A request, the instant the watchdog would trip, or a partial frame's timeout; on a wall
    // clock at least every 5 ms so fault injection is seen.
    double deadline = controller_->watchdog_deadline_s();
    for (const auto& [c, cl] : clients) {
      fds.push_back({c, POLLIN, 0});
      if (!cl.buf.empty())
        deadline = std::min(deadline, cl.partial_since_s + kPartialFrameTimeout_s);
    }
    if (!clock.is_virtual()) deadline = std::min(deadline, clock.now_s() + 0.005);
    const int n = clock.wait_fds(fds.data(), fds.size(), deadline);
    controller_->tick();
    const double now_s = clock.now_s();
    for (auto it = clients.begin(); it != clients.end();) {
      if (!it->second.buf.empty() && now_s - it->second.partial_since_s >= kPartialFrameTimeout_s) {
        ::close(it->first);  // a frame that never completes: the client is gone or broken
        controller_->disconnected(it->second.id);
        it = clients.erase(it);
      } else {
        ++it;
      }
    }
    if (n <= 0) continue;
    for (const auto& p : fds) {
      if (!p.revents) continue;
      if (p.fd == listen_fd_) {
        const int c = ::accept(listen_fd_, nullptr, nullptr);
        if (c >= 0) clients[c].id = ++connections;
        continue;
      }
      auto it = clients.find(p.fd);
      if (it == clients.end()) continue;
      TcpClient& cl = it->second;
      const ssize_t got = ::recv(p.fd, chunk, sizeof chunk, MSG_DONTWAIT);
      if (got == 0 || (got < 0 && errno != EAGAIN && errno != EINTR)) {
        ::close(p.fd);  // closed or broken: drop this client
        controller_->disconnected(cl.id);
        clients.erase(it);
        continue;
      }
      if (got < 0) continue;
      if (cl.buf.empty()) cl.partial_since_s = now_s;
      cl.buf.insert(cl.buf.end(), chunk, chunk + got);
      // Every whole frame: MBAP header (transaction, protocol, length, unit) then the PDU.
      long frame = 0;
      while ((frame = mbap_frame_bytes(cl.buf)) > 0) {
        if (!faults_.silent) {
          modbus_set_socket(ctx.get(), p.fd);
          serve_frame(ctx.get(), cl.buf.data(), frame, cl.id);
        }
        cl.buf.erase(cl.buf.begin(), cl.buf.begin() + frame);
        cl.partial_since_s = now_s;
      }
      const bool broken = frame < 0;
      if (broken) {
        ::close(p.fd);
        controller_->disconnected(cl.id);
        clients.erase(it);
      }
    }
  }
  for (const auto& [c, cl] : clients) ::close(c);
}

}  // namespace hilbench::turntable
