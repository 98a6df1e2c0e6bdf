#include "hilbench/turntable/client.hpp"

#include <modbus/modbus.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

namespace hilbench::turntable {

using namespace regs;

namespace {

std::string hex4(int v) {
  char b[8];
  std::snprintf(b, sizeof b, "0x%04X", v);
  return b;
}

int32_t mdeg(double v) {
  return static_cast<int32_t>(std::lround(v * 1000.0));
}

class ModbusClient final : public TurntableClient {
 public:
  explicit ModbusClient(TurntableUri uri) : uri_(std::move(uri)) {}
  ~ModbusClient() override {
    if (ctx_) {
      modbus_close(ctx_);
      modbus_free(ctx_);
    }
  }

  void connect(double watchdog_timeout_s) override {
    observe();
    std::lock_guard<std::mutex> g(mutex_);
    const uint16_t setup[3] = {heartbeat_counter_,
                               static_cast<uint16_t>(std::lround(watchdog_timeout_s * 1000.0)), 1};
    try {
      write_holding(kHoldHeartbeat, 3, setup, "heartbeat, watchdog timeout and remote mode");
    } catch (const TurntableError& e) {
      if (last_errno_ == EMBXSBUSY)
        throw TurntableError(uri_.text +
                             ": the controller is owned by another client (it answered "
                             "exception 06, server device busy, to taking remote control): "
                             "another program drives this table; nothing was sent to it");
      throw;
    }
    controlling_ = true;
  }

  void observe() override {
    std::lock_guard<std::mutex> g(mutex_);
    if (ctx_) {  // connected before: a fresh link
      modbus_close(ctx_);
      modbus_free(ctx_);
      ctx_ = nullptr;
    }
    // Protocol split from transport: everything below is the same for TCP and RTU.
    ctx_ = uri_.rtu() ? modbus_new_rtu(uri_.device.c_str(), uri_.baud, uri_.parity, 8, 1)
                      : modbus_new_tcp(uri_.host.c_str(), uri_.port);
    if (!ctx_) throw TurntableError(uri_.text + ": cannot create Modbus context");
    modbus_set_slave(ctx_, uri_.unit);
    // Wall time, also on a lockstep clock: there virtual time stands still while a request is
    // pending, so only a dead server takes this long.
    modbus_set_response_timeout(ctx_, 0, kResponseTimeoutUs);
    if (modbus_connect(ctx_) < 0)
      throw TurntableError(uri_.text + ": cannot connect: " + modbus_strerror(errno));
    uint16_t id[kInHeaderCount];
    read_input(kInMagic, kInHeaderCount, id, "controller identity");
    if (id[kInMagic] != kMagic || id[kInVersion] != kMapVersion)
      throw TurntableError(uri_.text + ": not a hilbench register map v" +
                           std::to_string(kMapVersion) + " controller (identity " +
                           hex4(id[kInMagic]) + ", version " + std::to_string(id[kInVersion]) +
                           ")");
    for (int a = 0; a < kAxes; ++a) {
      uint16_t r[kLimUsed];
      read_input(static_cast<uint16_t>(kInLimitBase + a * kInLimitStride), kLimUsed, r,
                 std::string(kAxisNames[a]) + " limits");
      AxisLimits& l = limits_[a];
      l.min_deg = get_i32(r + kLimMinPos) / 1000.0;
      l.max_deg = get_i32(r + kLimMaxPos) / 1000.0;
      l.max_rate_dps = get_i32(r + kLimMaxRate) / 1000.0;
      l.max_accel_dps2 = get_i32(r + kLimMaxAccel) / 1000.0;
      l.continuous = r[kLimContinuous] != 0;
    }
  }

  const TableLimits& limits() const override { return limits_; }

  TableState poll() override {
    std::lock_guard<std::mutex> g(mutex_);
    uint16_t r[kInPollCount];
    read_input(kInPollBase, kInPollCount, r, "axis status");
    TableState s;
    s.controller_time_s = ((static_cast<uint32_t>(r[kInPollTimeMs - kInPollBase]) << 16) |
                           r[kInPollTimeMs - kInPollBase + 1]) /
                          1000.0;
    const uint16_t gs = r[kInPollGlobal - kInPollBase];
    s.table = {(gs & kGsRemote) != 0, (gs & kGsWatchdogTripped) != 0, (gs & kGsEmergencyStop) != 0,
               (gs & kGsOwned) != 0, r[kInPollWatchdogMs - kInPollBase] / 1000.0};
    for (int a = 0; a < kAxes; ++a) {
      const uint16_t* b = r + (kInAxisBase - kInPollBase) + a * kInAxisStride;
      AxisState& ax = s.axes[a];
      ax.flags = decode_flags(b[kInStatus]);
      ax.fault = decode_fault(b[kInFault]);
      ax.mode = decode_mode(b[kInMode]);
      ax.position_deg = get_i32(b + kInPosition) / 1000.0;
      ax.rate_dps = get_i32(b + kInRate) / 1000.0;
      ax.target_deg = get_i32(b + kInTarget) / 1000.0;
    }
    return s;
  }

  void command(int axis, const AxisCommand& cmd) override {
    if (axis < 0 || axis >= kAxes) throw LimitError("no axis " + std::to_string(axis));
    if (auto v = check_command(limits_[axis], axis, cmd)) throw LimitError(v->message);
    uint16_t h[kCmdCount] = {};
    put_i32(h + kCmdTarget, mdeg(cmd.target_deg));
    put_i32(h + kCmdRate, mdeg(cmd.rate_dps));
    put_i32(h + kCmdAccel, mdeg(cmd.accel_dps2));
    put_i32(h + kCmdAmplitude, mdeg(cmd.amplitude_deg));
    put_i32(h + kCmdFrequency, mdeg(cmd.frequency_hz));
    put_i32(h + kCmdPhase, mdeg(cmd.phase_deg));
    h[kCmdCommand] = encode(cmd.command);
    std::lock_guard<std::mutex> g(mutex_);
    // Parameters and command in one request: the controller never sees a half-written command.
    write_holding(static_cast<uint16_t>(kHoldAxisBase + axis * kHoldAxisStride), kCmdCount, h,
                  std::string(kAxisNames[axis]) + " command");
  }

  void heartbeat() override {
    std::lock_guard<std::mutex> g(mutex_);
    ++heartbeat_counter_;
    write_holding(kHoldHeartbeat, 1, &heartbeat_counter_, "heartbeat");
  }

  void stop_all() noexcept override {
    if (!controlling_) return;  // never took the table: it is someone else's to stop
    // One request for all three axes (their command blocks are contiguous): no axis waits on the
    // others' timeouts when the link is failing. Acceleration 0: the controller's maximum.
    uint16_t h[kAxes * kHoldAxisStride] = {};
    for (int a = 0; a < kAxes; ++a) h[a * kHoldAxisStride + kCmdCommand] = encode(Command::kStop);
    try {
      std::lock_guard<std::mutex> g(mutex_);
      write_holding(kHoldAxisBase, kAxes * kHoldAxisStride, h, "stop of every axis");
    } catch (...) {  // teardown: the link may be the thing that failed
    }
  }

  void release() noexcept override {
    if (!controlling_) return;
    controlling_ = false;
    const uint16_t setup[3] = {heartbeat_counter_, 0, 0};  // heartbeat, watchdog off, local
    try {
      std::lock_guard<std::mutex> g(mutex_);
      write_holding(kHoldHeartbeat, 3, setup, "watchdog off and local mode");
    } catch (...) {  // teardown: the link may be the thing that failed
    }
  }

  std::string describe() const override { return uri_.text; }

 private:
  // Retries a transaction on a timeout; other errors (exception replies) are final.
  template <typename F>
  void transact(F&& f, const std::string& what, uint16_t addr, int count) {
    constexpr int kTries = 3;
    for (int attempt = 1;; ++attempt) {
      if (f() >= 0) return;
      const int err = errno;
      last_errno_ = err;
      const bool timeout = err == ETIMEDOUT || err == EAGAIN;
      if (timeout && attempt < kTries) continue;
      const std::string regs = " (registers " + hex4(addr) + ".." + hex4(addr + count - 1) + ")";
      if (timeout)
        throw TurntableError("no reply from " + uri_.text + " to " + what + regs + " (" +
                             std::to_string(kTries) + " tries of " +
                             std::to_string(kResponseTimeoutUs / 1000) + " ms)");
      throw TurntableError(uri_.text + ": " + what + regs + ": " + modbus_strerror(err));
    }
  }
  void read_input(uint16_t addr, int count, uint16_t* dst, const std::string& what) {
    transact([&] { return modbus_read_input_registers(ctx_, addr, count, dst); }, "reading " + what,
             addr, count);
  }
  void write_holding(uint16_t addr, int count, const uint16_t* src, const std::string& what) {
    transact([&] { return modbus_write_registers(ctx_, addr, count, src); }, "writing " + what,
             addr, count);
  }

  static constexpr uint32_t kResponseTimeoutUs = 500'000;
  TurntableUri uri_;
  modbus_t* ctx_ = nullptr;
  std::mutex
      mutex_;  // libmodbus contexts are not thread-safe; the heartbeat thread shares this one
  TableLimits limits_{};
  uint16_t heartbeat_counter_ = 0;
  int last_errno_ = 0;
  bool controlling_ = false;  // connect() took remote control: stop and release are ours to send
};

}  // namespace

std::unique_ptr<TurntableClient> make_turntable_client(const std::string& uri, core::Clock* clock) {
  TurntableUri u = parse_turntable_uri(uri);
  if (u.can()) return make_can_client(u, clock);
  return std::make_unique<ModbusClient>(std::move(u));
}

Heartbeat::Heartbeat(TurntableClient& client, core::Clock& clock, double period_s)
    : client_(client) {
  thread_ = core::Thread(clock, "turntable heartbeat", [this, &clock, period_s] {
    double next = clock.now_s();
    while (running_) {
      next += period_s;
      while (running_ && clock.now_s() < next) clock.sleep_until_s(next);
      if (!running_) break;
      try {
        client_.heartbeat();
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> g(mutex_);
        error_ = e.what();
        failed_ = true;
        return;
      }
    }
  });
}

Heartbeat::~Heartbeat() {
  running_ = false;
  thread_.join();
}

std::string Heartbeat::error() const {
  std::lock_guard<std::mutex> g(mutex_);
  return error_;
}

}  // namespace hilbench::turntable
