// The turntable over SocketCAN: one CiA 402 drive per axis. Set-points and the controlword go in
// RPDOs, the drives' state comes back in TPDOs on SYNC, configuration and the device-control state
// machine use confirmed SDO writes (so a refusal comes back as a named abort code), and both sides
// supervise each other's heartbeat.
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>

#include "hilbench/turntable/can.hpp"
#include "hilbench/turntable/canopen.hpp"
#include "hilbench/turntable/client.hpp"

namespace hilbench::turntable {

using namespace canopen;

namespace {

constexpr auto kSdoTimeout = std::chrono::milliseconds(200);  // per try, of the bench's time
// Seven frames on a 500 kbit/s bus take ~1 ms; 3 tries of 30 ms name a lost node before the run
// engine's own silence check (1 s) fires.
constexpr auto kSyncTimeout = std::chrono::milliseconds(30);

double seconds(std::chrono::milliseconds ms) {
  return s_from_ms(static_cast<double>(ms.count()));
}
constexpr int kTries = 3;
constexpr uint16_t kProducerMs = 100;  // the drives' heartbeat period (drive time)

class CanClient final : public TurntableClient {
 public:
  CanClient(TurntableUri uri, core::Clock* clock)
      : uri_(std::move(uri)), clock_(clock ? clock : &own_clock_), cv_(*clock_) {}
  ~CanClient() override {
    running_ = false;
    rx_.join();
  }

  void connect(double watchdog_timeout_s) override {
    open_and_identify();
    for (int a = 0; a < kAxes; ++a) {
      sdo_write(a, od::kProducerHeartbeat, 0, kProducerMs, 2);
      const auto wd_ms = static_cast<uint32_t>(std::lround(watchdog_timeout_s * 1000.0));
      sdo_write(a, od::kConsumerHeartbeat, 1,
                (static_cast<uint32_t>(kMasterNodeId) << 16) | std::min(wd_ms, 0xFFFFu), 4);
    }
    controlling_ = true;
    {
      std::lock_guard<std::mutex> g(m_);
      for (auto& n : nodes_) n.last_heartbeat_s = clock_->now_s();
      supervising_ = true;
    }
    send(nmt(NmtCommand::kStart, 0));
    heartbeat();
    // Shutdown -> switch on -> enable operation. A drive found in fault stays there: the run
    // refuses to start on a faulted axis, and a person decides about the reset.
    for (int a = 0; a < kAxes; ++a)
      if (drive_state(read_statusword(a)) != DriveState::kFault) enable(a);
  }

  // SDO reads only; its polls send SYNC, which changes no drive's state (the drives answer with
  // their TPDOs). No heartbeat, NMT or controlword: the drives stay as their owner set them.
  void observe() override { open_and_identify(); }

  void open_and_identify() {
    if (socket_) return;  // observed first, then taken: one socket, one receiver
    try {
      socket_ = std::make_unique<can::Socket>(uri_.interface, clock_);
      socket_->count_on(can::wire_to_drives(uri_.interface), can::wire_to_bench(uri_.interface));
    } catch (const can::CanError& e) {
      throw TurntableError(uri_.text + ": " + e.what());
    }
    running_ = true;
    rx_ = core::Thread(*clock_, "CAN client receiver", [this] { rx_loop(); });
    for (int a = 0; a < kAxes; ++a) {
      const uint32_t type = sdo_read(a, od::kDeviceType, 0);
      if ((type & 0xFFFF) != 402)
        throw TurntableError(node_name(a) + ": not a CiA 402 drive (device type " + hex(type, 8) +
                             ")");
      AxisLimits& l = limits_[a];
      l.min_deg = from_inc(static_cast<int32_t>(sdo_read(a, od::kSoftwareLimit, 1)));
      l.max_deg = from_inc(static_cast<int32_t>(sdo_read(a, od::kSoftwareLimit, 2)));
      l.max_rate_dps = from_inc(sdo_read(a, od::kMaxProfileVelocity, 0));
      l.max_accel_dps2 = from_inc(sdo_read(a, od::kMaxAcceleration, 0));
      l.continuous = sdo_read(a, od::kContinuousAxis, 0) != 0;
    }
  }

  const TableLimits& limits() const override { return limits_; }

  TableState poll() override {
    check_latched();
    TableState s;
    s.controller_time_s = clock_->now_s();  // CiA 402 drives carry no time: the bench's SYNC time
    if (controlling_) {
      sync_round();
      check_heartbeats();
    } else {
      // An observer sends no SYNC (a bus has one SYNC producer, and drives not yet operational
      // send no PDOs): each drive's state by SDO reads, which change nothing.
      for (int a = 0; a < kAxes; ++a) {
        const auto sw = static_cast<uint16_t>(sdo_read(a, od::kStatusword, 0));
        const auto pos = static_cast<int32_t>(sdo_read(a, od::kPositionActual, 0));
        const auto vel = static_cast<int32_t>(sdo_read(a, od::kVelocityActual, 0));
        const auto mode = static_cast<int8_t>(sdo_read(a, od::kModesDisplay, 0));
        const auto err = static_cast<uint16_t>(sdo_read(a, od::kErrorCode, 0));
        std::lock_guard<std::mutex> g(m_);
        NodeState& n = nodes_[a];
        n.statusword = sw, n.position_inc = pos, n.velocity_inc = vel, n.mode = mode;
        n.error_code = err;
      }
    }
    std::lock_guard<std::mutex> g(m_);
    s.table.remote = true;  // CiA 402 drives on the bus obey the bus
    for (int a = 0; a < kAxes; ++a) {
      const NodeState& n = nodes_[a];
      AxisState& ax = s.axes[a];
      ax.position_deg = from_inc(n.position_inc);
      ax.rate_dps = from_inc(n.velocity_inc);
      ax.target_deg = target_deg_[a];
      const DriveState st = drive_state(n.statusword);
      const bool moving = n.statusword & (1u << 14);
      // CiA 402 decoded into the model's words: no other transport's numbers on the way.
      ax.flags.enabled = st == DriveState::kOperationEnabled;
      ax.flags.moving = moving;
      ax.flags.in_position = (n.statusword & sw::kTargetReached) && !moving;
      ax.flags.homed = n.statusword & sw::kHomed;
      if (st == DriveState::kFault || st == DriveState::kFaultReactionActive) {
        ax.flags.fault = true;
        ax.fault = fault_for_emcy(n.error_code);
      } else if (st == DriveState::kQuickStopActive) {
        ax.flags.fault = true;
        ax.fault = turntable::Fault::kEmergencyStop;
      }
      ax.mode = axis_mode_of(n.mode);
      if (!moving) ax.mode = turntable::Mode::kIdle;
    }
    return s;
  }

  void command(int axis, const AxisCommand& cmd) override {
    if (axis < 0 || axis >= kAxes) throw LimitError("no axis " + std::to_string(axis));
    if (auto v = check_command(limits_[axis], axis, cmd)) throw LimitError(v->message);
    check_latched();
    constexpr uint16_t kOp = cw::kEnableOperationCmd | cw::kChangeImmediately;
    switch (cmd.command) {
      case turntable::Command::kMove:
        send_rpdo3(axis, 0, to_uinc(cmd.accel_dps2));
        send_rpdo2(axis, to_inc(cmd.target_deg), to_uinc(cmd.rate_dps));
        set_point(axis, op_mode_for(cmd.command), kOp, "move");
        set_target(axis, cmd.target_deg);
        break;
      case turntable::Command::kHome:
        set_point(axis, op_mode_for(cmd.command), kOp, "home");
        set_target(axis, 0);
        break;
      case turntable::Command::kSine:
        sdo_write(axis, od::kSineAmplitude, 0, static_cast<uint32_t>(to_inc(cmd.amplitude_deg)), 4);
        sdo_write(axis, od::kSineFrequency, 0, to_uinc(cmd.frequency_hz), 4);
        sdo_write(axis, od::kSinePhase, 0, static_cast<uint32_t>(to_inc(cmd.phase_deg)), 4);
        send_rpdo2(axis, to_inc(cmd.target_deg), to_uinc(limits_[axis].max_rate_dps));
        set_point(axis, op_mode_for(cmd.command), kOp, "sine");
        set_target(axis, cmd.target_deg);
        break;
      case turntable::Command::kRate: {
        send_rpdo3(axis, to_inc(cmd.rate_dps), to_uinc(cmd.accel_dps2));
        send_rpdo1(axis, kOp, op_mode_for(cmd.command));
        sync_round();
        std::lock_guard<std::mutex> g(m_);
        if (nodes_[axis].statusword & sw::kInternalLimit)
          throw TurntableError(node_name(axis) + ": refused the rate command (statusword " +
                               hex(nodes_[axis].statusword, 4) + ": internal limit active)");
        break;
      }
      case turntable::Command::kStop:
        sdo_write(axis, od::kProfileDeceleration, 0, to_uinc(cmd.accel_dps2), 4);
        send_rpdo1(axis, kOp | cw::kHalt, mode_[axis]);
        break;
      case turntable::Command::kEmergencyStop:
        send_rpdo1(axis, cw::kQuickStopCmd, mode_[axis]);
        break;
      case turntable::Command::kEnable:
        enable(axis);
        break;
      case turntable::Command::kDisable:
        write_controlword(axis, cw::kDisableOperation);
        break;
      case turntable::Command::kFaultReset: {
        const DriveState st = drive_state(read_statusword(axis));
        if (st == DriveState::kFault) {
          write_controlword(axis, 0);  // fault reset acts on the rising edge of bit 7
          write_controlword(axis, cw::kFaultReset);
          const DriveState after = drive_state(read_statusword(axis));
          if (after == DriveState::kFault)
            throw TurntableError(
                node_name(axis) +
                ": fault reset refused (the axis is still moving or still faulty)");
          std::lock_guard<std::mutex> g(m_);
          nodes_[axis].emcy.clear();
        } else if (st == DriveState::kQuickStopActive) {
          write_controlword(axis, cw::kDisableVoltage);
        }
        enable(axis);
        break;
      }
      case turntable::Command::kNone:
        break;
    }
  }

  void heartbeat() override { send(canopen::heartbeat(kMasterNodeId, NmtState::kOperational)); }

  // Handed back after a clean end: the drives stop watching the bench's heartbeat (consumer time
  // 0), so a run or a manual move that ended does not leave them to trip when this process goes.
  void release() noexcept override {
    if (!controlling_) return;
    controlling_ = false;
    for (int a = 0; a < kAxes; ++a) {
      try {
        sdo_write(a, od::kConsumerHeartbeat, 1, 0, 4);
      } catch (...) {  // teardown: the bus may be the thing that failed
      }
    }
  }

  void stop_all() noexcept override {
    if (!controlling_) return;  // never took the drives: they are someone else's to stop
    // Halt every drive at its profile deceleration; no waiting: the bus may be the thing that
    // failed.
    for (int a = 0; a < kAxes; ++a) {
      try {
        send_rpdo1(a, cw::kEnableOperationCmd | cw::kHalt, mode_[a]);
      } catch (...) {
      }
    }
  }

  std::string describe() const override { return uri_.text; }

  std::string fault_detail(int axis) const override {
    std::lock_guard<std::mutex> g(m_);
    return nodes_[axis].emcy;
  }

 private:
  bool controlling_ = false;
  struct NodeState {
    uint16_t statusword = 0, error_code = 0;
    int8_t mode = 0;
    int32_t position_inc = 0, velocity_inc = 0;
    uint64_t tpdo1_seq = 0, tpdo2_seq = 0;
    double last_heartbeat_s = 0;
    uint8_t nmt = 0;
    bool seen_operational = false;  // NMT states are judged once it was seen operational
    std::optional<SdoReply> sdo;
    std::string emcy;  // the last EMCY that reported an error, as text
  };

  std::string node_name(int axis) const {
    return uri_.text + " node " + std::to_string(uri_.nodes[axis]) + " (" + kAxisNames[axis] + ")";
  }
  void set_target(int axis, double deg) {  // read by poll() on another thread
    std::lock_guard<std::mutex> g(m_);
    target_deg_[axis] = deg;
  }
  int axis_of_node(int node) const {
    for (int a = 0; a < kAxes; ++a)
      if (uri_.nodes[a] == node) return a;
    return -1;
  }

  void send(const can::Frame& f) {
    try {
      socket_->send(f);
    } catch (const can::CanError& e) {
      throw TurntableError(uri_.text + ": " + e.what());
    }
  }
  void send_rpdo1(int a, uint16_t controlword, OpMode mode) {
    mode_[a] = mode;
    send(encode(uri_.nodes[a], Rpdo1{controlword, static_cast<int8_t>(mode)}));
  }
  void send_rpdo2(int a, int32_t target_inc, uint32_t velocity) {
    send(encode(uri_.nodes[a], Rpdo2{target_inc, velocity}));
  }
  void send_rpdo3(int a, int32_t target_velocity, uint32_t acceleration) {
    send(encode(uri_.nodes[a], Rpdo3{target_velocity, acceleration}));
  }

  // The CiA 402 set-point handshake: raise "new set-point", wait for the drive's acknowledge
  // (statusword bit 12) or its refusal (bit 11, internal limit), then lower the bit again.
  void set_point(int a, OpMode mode, uint16_t controlword, const char* what) {
    send_rpdo1(a, controlword, mode);  // a low bit first, so the next one is a rising edge
    send_rpdo1(a, controlword | cw::kNewSetPoint, mode);
    for (int round = 0; round < 10; ++round) {
      sync_round();
      uint16_t s;
      {
        std::lock_guard<std::mutex> g(m_);
        s = nodes_[a].statusword;
      }
      if (s & sw::kSetPointAck) {
        send_rpdo1(a, controlword, mode);
        return;
      }
      if (s & sw::kInternalLimit) {
        send_rpdo1(a, controlword, mode);
        throw TurntableError(node_name(a) + ": refused the " + what + " set-point (statusword " +
                             hex(s, 4) + ": internal limit active, state " +
                             drive_state_name(drive_state(s)) + ")");
      }
    }
    throw TurntableError(node_name(a) + ": no acknowledge of the " + what +
                         " set-point after 10 SYNC cycles");
  }

  uint16_t read_statusword(int a) { return static_cast<uint16_t>(sdo_read(a, od::kStatusword, 0)); }
  void write_controlword(int a, uint16_t c) { sdo_write(a, od::kControlword, 0, c, 2); }

  // Walks the device-control state machine to "operation enabled", checking each step.
  void enable(int a) {
    const std::pair<uint16_t, DriveState> steps[] = {
        {cw::kShutdown, DriveState::kReadyToSwitchOn},
        {cw::kSwitchOnCmd, DriveState::kSwitchedOn},
        {cw::kEnableOperationCmd, DriveState::kOperationEnabled}};
    DriveState st = drive_state(read_statusword(a));
    if (st == DriveState::kOperationEnabled) return;
    for (const auto& [word, want] : steps) {
      if (st == DriveState::kSwitchedOn && want != DriveState::kOperationEnabled) continue;
      if (st == DriveState::kReadyToSwitchOn && want == DriveState::kReadyToSwitchOn) continue;
      write_controlword(a, word);
      st = drive_state(read_statusword(a));
      if (st != want)
        throw TurntableError(node_name(a) + ": controlword " + hex(word, 4) +
                             " left the drive in '" + drive_state_name(st) + "', expected '" +
                             drive_state_name(want) + "'");
    }
    mode_[a] = OpMode::kNone;
  }

  SdoReply sdo_transfer(int a, const can::Frame& request, const std::string& what) {
    std::lock_guard<std::mutex> serial(sdo_mutex_);
    const uint16_t index = get_u16(&request.data[1]);
    const uint8_t sub = request.data[3];
    for (int attempt = 1; attempt <= kTries; ++attempt) {
      check_latched();
      {
        std::lock_guard<std::mutex> g(m_);
        nodes_[a].sdo.reset();
      }
      send(request);
      std::unique_lock<std::mutex> lk(m_);
      const bool got = cv_.wait_until(lk, clock_->now_s() + seconds(kSdoTimeout), [&] {
        const auto& r = nodes_[a].sdo;
        return (r && r->index == index && r->sub == sub) || !latched_.empty();
      });
      if (!got) continue;
      if (!latched_.empty()) break;
      const SdoReply r = *nodes_[a].sdo;
      if (r.kind == SdoReply::Kind::kAbort)
        throw TurntableError(node_name(a) + ": SDO " + what + " " + object_name(index, sub) +
                             " aborted: " + hex(r.value, 8) + " " + sdo_abort_name(r.value));
      return r;
    }
    check_latched();
    throw TurntableError(node_name(a) + ": no SDO reply to the " + what + " of " +
                         object_name(index, sub) + " (" + std::to_string(kTries) + " tries of " +
                         std::to_string(kSdoTimeout.count()) + " ms)");
  }
  uint32_t sdo_read(int a, uint16_t index, uint8_t sub) {
    const SdoReply r = sdo_transfer(a, sdo_upload(uri_.nodes[a], index, sub), "read");
    if (r.kind != SdoReply::Kind::kUploaded)
      throw TurntableError(node_name(a) + ": SDO read of " + object_name(index, sub) +
                           " answered with a download confirmation");
    return r.value;
  }
  void sdo_write(int a, uint16_t index, uint8_t sub, uint32_t value, uint8_t size) {
    const SdoReply r = sdo_transfer(a, sdo_download(uri_.nodes[a], index, sub, value, size),
                                    "write (" + std::to_string(static_cast<int32_t>(value)) + ")");
    if (r.kind != SdoReply::Kind::kDownloaded)
      throw TurntableError(node_name(a) + ": SDO write of " + object_name(index, sub) +
                           " answered with an upload");
  }

  // SYNC, then every drive's two TPDOs.
  void sync_round() {
    std::lock_guard<std::mutex> serial(sync_mutex_);
    for (int attempt = 1; attempt <= kTries; ++attempt) {
      uint64_t seq;
      {
        std::lock_guard<std::mutex> g(m_);
        seq = ++sync_seq_;
      }
      send(canopen::sync());
      std::unique_lock<std::mutex> lk(m_);
      const bool all = cv_.wait_until(lk, clock_->now_s() + seconds(kSyncTimeout), [&] {
        if (!latched_.empty()) return true;
        for (const auto& n : nodes_)
          if (n.tpdo1_seq < seq || n.tpdo2_seq < seq) return false;
        return true;
      });
      if (!latched_.empty()) {
        lk.unlock();
        check_latched();
      }
      if (all) return;
      if (attempt == kTries) {
        std::string missing;
        for (int a = 0; a < kAxes; ++a)
          if (nodes_[a].tpdo1_seq < seq || nodes_[a].tpdo2_seq < seq)
            missing += (missing.empty() ? "" : ", ") + std::string("node ") +
                       std::to_string(uri_.nodes[a]) + " (" + kAxisNames[a] + ")";
        throw TurntableError(uri_.text + ": no TPDO after SYNC from " + missing + " (" +
                             std::to_string(kTries) + " tries of " +
                             std::to_string(kSyncTimeout.count()) + " ms)");
      }
    }
  }

  void check_heartbeats() {
    std::lock_guard<std::mutex> g(m_);
    if (!supervising_) return;
    // 5 producer periods of drive time; on a scaled wall clock never less than 0.25 s of wall time
    // (a busy host). Virtual time needs no such margin.
    const auto* wall = dynamic_cast<const core::WallClock*>(clock_);
    const double limit_s = std::max(s_from_ms(5 * kProducerMs), wall ? 0.25 * wall->scale() : 0.0);
    const double now = clock_->now_s();
    for (int a = 0; a < kAxes; ++a) {
      const double silent_s = now - nodes_[a].last_heartbeat_s;
      if (silent_s > limit_s) {
        char b[160];
        std::snprintf(b, sizeof b, ": heartbeat lost (none for %.2f s; producer time %u ms)",
                      silent_s, kProducerMs);
        latched_ = node_name(a) + b;
      }
    }
  }

  void check_latched() {
    std::lock_guard<std::mutex> g(m_);
    if (!latched_.empty()) throw TurntableError(latched_);
  }

  void latch(const std::string& what) {  // with m_ held; the first failure is the one reported
    if (latched_.empty()) latched_ = what;
  }

  void rx_loop() {
    while (running_) {
      can::Received r;
      try {
        r = socket_->receive_until(core::kNever);
      } catch (const can::CanError& e) {
        std::lock_guard<std::mutex> g(m_);
        latch(uri_.text + ": " + e.what());
        cv_.notify_all();
        return;
      }
      if (r.kind == can::Received::Kind::kTimeout) continue;
      std::lock_guard<std::mutex> g(m_);
      if (r.kind == can::Received::Kind::kBusError) {
        if (r.bus_off) latch(uri_.text + ": CAN controller bus-off (" + r.bus_message + ")");
        cv_.notify_all();
        continue;
      }
      const can::Frame& f = r.frame;
      const int a = axis_of_node(node_of(f.id));
      if (a < 0) continue;
      NodeState& n = nodes_[a];
      const uint32_t fn = function_of(f.id);
      if (fn == kTpdo1 || fn == kTpdo2) {
        const auto t1 = decode_tpdo1(f);
        const auto t2 = decode_tpdo2(f);
        if (fn == kTpdo1 ? !t1 : !t2) {
          latch(node_name(a) + ": " + (fn == kTpdo1 ? "TPDO1 " : "TPDO2 ") + hex(f.id, 3) +
                " has " + std::to_string(f.len) + " data bytes, expected " +
                std::to_string(fn == kTpdo1 ? kTpdo1Len : kTpdo2Len) + " (" + pdo_objects(fn) +
                ")");
        } else if (fn == kTpdo1) {
          n.statusword = t1->statusword;
          n.mode = t1->mode;
          n.error_code = t1->error_code;
          n.tpdo1_seq = sync_seq_;
        } else {
          n.position_inc = t2->position_inc;
          n.velocity_inc = t2->velocity_inc;
          n.tpdo2_seq = sync_seq_;
        }
      } else if (fn == kSdoTx) {
        n.sdo = parse_sdo_reply(f);
      } else if (fn == kHeartbeat) {
        if (f.len < 1) continue;
        n.nmt = f.data[0];
        n.last_heartbeat_s = clock_->now_s();
        if (supervising_ && f.data[0] == static_cast<uint8_t>(NmtState::kBootUp))
          latch(node_name(a) + ": the drive restarted (boot-up message): its state is lost");
        if (f.data[0] == static_cast<uint8_t>(NmtState::kOperational))
          n.seen_operational = true;
        else if (n.seen_operational && f.data[0] != static_cast<uint8_t>(NmtState::kBootUp))
          latch(node_name(a) + ": NMT state '" + nmt_state_name(f.data[0]) +
                "' (heartbeat), expected operational: its PDOs have stopped");
      } else if (fn == kEmcy && f.id != kSync) {
        if (const auto e = parse_emcy(f)) {
          if (e->code == 0x8210)
            latch(node_name(a) + ": EMCY 0x8210 PDO not processed due to length error");
          else if (e->code != 0)
            n.emcy = "node " + std::to_string(uri_.nodes[a]) + " EMCY " + hex(e->code, 4) + " " +
                     emcy_name(e->code) + ", error register " + hex(e->error_register, 2);
        } else {
          latch(node_name(a) + ": EMCY " + hex(f.id, 3) + " has " + std::to_string(f.len) +
                " data bytes, expected 8");
        }
      }
      cv_.notify_all();
    }
  }

  TurntableUri uri_;
  core::WallClock own_clock_{1.0};
  core::Clock* clock_;
  core::Condition cv_;
  std::unique_ptr<can::Socket> socket_;
  std::atomic<bool> running_{false};
  core::Thread rx_;
  mutable std::mutex m_;
  std::mutex sdo_mutex_, sync_mutex_;
  std::array<NodeState, kAxes> nodes_{};
  uint64_t sync_seq_ = 0;
  bool supervising_ = false;
  std::string latched_;
  TableLimits limits_{};
  std::array<double, kAxes> target_deg_{};
  std::array<OpMode, kAxes> mode_{OpMode::kNone, OpMode::kNone, OpMode::kNone};
};

}  // namespace

std::unique_ptr<TurntableClient> make_can_client(const TurntableUri& uri, core::Clock* clock) {
  return std::make_unique<CanClient>(uri, clock);
}

}  // namespace hilbench::turntable
