#include "hilbench/turntable/cia402_sim.hpp"

#include <linux/can/error.h>

#include <cmath>
#include <cstdlib>

#include "hilbench/turntable/canopen.hpp"

namespace hilbench::turntable {

using namespace canopen;

// One drive: its NMT and CiA 402 state, the object dictionary entries it keeps, and what it does
// with a frame addressed to it; the motion is the shared AxisDynamics of its axis, handed in with
// the table locked.
class CanTableServer::Drive {
 public:
  Drive(CanTableServer& bus, int id, int axis, double now)
      : bus_(bus), id_(id), axis_(axis), last_master_hb_s_(now) {}
  int id() const { return id_; }
  int axis() const { return axis_; }
  bool operational() const { return nmt_ == NmtState::kOperational; }
  bool stopped() const { return nmt_ == NmtState::kStopped; }

  /// Everything a frame is lost to on this drive's way out (a silent node, a full queue).
  void send(const can::Frame& f) const;
  void on_nmt(NmtCommand c);
  void on_master_heartbeat(double now);
  void on_sdo(AxisDynamics& ax, const can::Frame& f, double now);
  void on_rpdo(uint32_t function, AxisDynamics& ax, const can::Frame& f, double now);
  void send_tpdos(const AxisDynamics& ax) const;
  /// What the drive does on its own at `now`: its consumer watchdog, a new fault, the end of a
  /// quick stop, its heartbeat.
  void tick(AxisDynamics& ax, double now);
  /// The next instant tick() has something to do (kNever for none).
  double next_event_s() const;

 private:
  struct Entry {
    uint32_t value;
    uint8_t size;
    bool writable;
  };
  struct Lookup {
    bool object = false;         // the index exists
    std::optional<Entry> entry;  // and the subindex
  };
  void emcy(uint16_t code);
  uint16_t statusword(const AxisDynamics& ax) const;
  bool start_motion(AxisDynamics& ax, double now);
  void on_controlword(AxisDynamics& ax, uint16_t c, int8_t mode, double now);
  Lookup entry(uint16_t index, uint8_t sub, const AxisDynamics& ax) const;
  /// An SDO download's value stored: 0, or the abort code that refuses it.
  uint32_t store(uint16_t index, uint32_t v, AxisDynamics& ax, double now);

  CanTableServer& bus_;
  int id_ = 0;
  int axis_ = 0;
  NmtState nmt_ = NmtState::kPreOperational;
  DriveState state_ = DriveState::kSwitchOnDisabled;
  uint16_t controlword_ = 0;
  int8_t mode_ = 0;
  int32_t target_inc_ = 0;
  uint32_t profile_velocity_ = 10'000, profile_acceleration_ = 10'000, profile_deceleration_ = 0;
  int32_t target_velocity_ = 0;
  int32_t sine_amplitude_ = 0, sine_phase_ = 0;
  uint32_t sine_frequency_ = 0;
  uint16_t producer_ms_ = 0;
  uint32_t consumer_ = 0;  // producer node << 16 | ms
  double last_master_hb_s_ = 0, next_hb_s_ = 0;
  bool watchdog_tripped_ = false;
  bool set_point_ack_ = false, internal_limit_ = false;
  uint16_t error_code_ = 0;
  turntable::Fault reported_ = turntable::Fault::kNone;
};

void CanTableServer::Drive::send(const can::Frame& f) const {
  if (bus_.faults_.silent_node.load() == id_) return;
  try {
    bus_.socket_->send(f);
    ++bus_.frames_tx_;
  } catch (const can::CanError&) {  // a full queue: the frame is lost, as on a real bus
  }
}

void CanTableServer::Drive::emcy(uint16_t code) {
  error_code_ = code;
  send(canopen::emcy(id_, Emcy{code, static_cast<uint8_t>(code ? 0x01 : 0x00)}));
}

// The statusword as the drive shows it now (the state bits plus the motion bits).
uint16_t CanTableServer::Drive::statusword(const AxisDynamics& ax) const {
  uint16_t s = state_bits(state_) | sw::kRemote;
  const AxisFlags st = ax.flags();
  if (st.in_position) s |= sw::kTargetReached;
  if (mode_ == static_cast<int8_t>(OpMode::kProfileVelocity) &&
      std::abs(ax.rate_dps() * kIncPerDeg - target_velocity_) < 1.0)
    s |= sw::kTargetReached;  // profile velocity: the velocity is reached
  if (set_point_ack_) s |= sw::kSetPointAck;
  if (internal_limit_) s |= sw::kInternalLimit;
  if (ax.fault() == turntable::Fault::kFollowingError) s |= sw::kFollowingError;
  if (st.moving) s |= 1u << 14;  // manufacturer-specific: moving
  if (st.homed) s |= sw::kHomed;
  return s;
}

// Starts what the mode asks for; a refusal sets "internal limit active" and is not acknowledged.
bool CanTableServer::Drive::start_motion(AxisDynamics& ax, double now) {
  const ModeMapping* m = mapping_of(mode_);
  if (!m) {
    internal_limit_ = true;
    return false;
  }
  // The parameters of the command the mode stands for, from the objects it reads (CiA 402-2:
  // 0x607A target, 0x6081 profile velocity, 0x6083 acceleration, 0x60FF target velocity; the sine
  // objects are this drive's own); homing takes none.
  AxisCommand c{m->command};
  if (m->command == turntable::Command::kMove)
    c = {m->command, from_inc(target_inc_), from_inc(profile_velocity_),
         from_inc(profile_acceleration_)};
  else if (m->command == turntable::Command::kRate)
    c = {m->command, 0, from_inc(target_velocity_), from_inc(profile_acceleration_)};
  else if (m->command == turntable::Command::kSine)
    c = {m->command,
         from_inc(target_inc_),
         0,
         0,
         from_inc(sine_amplitude_),
         from_inc(sine_frequency_),
         from_inc(sine_phase_)};
  const bool ok = !ax.apply(c, now, axis_);
  internal_limit_ = !ok;
  return ok;
}

void CanTableServer::Drive::on_controlword(AxisDynamics& ax, uint16_t c, int8_t mode, double now) {
  const uint16_t prev = controlword_;
  controlword_ = c;
  if (auto next = next_state(state_, c, prev)) {
    const DriveState from = state_;
    state_ = *next;
    if (from == DriveState::kFault) {
      ax.apply(AxisCommand{turntable::Command::kFaultReset}, now, axis_);
      if (ax.fault() != turntable::Fault::kNone) {
        state_ = DriveState::kFault;  // still moving or still faulty: stays in fault
      } else {
        reported_ = turntable::Fault::kNone;
        emcy(0x0000);  // error reset
      }
    }
    if (state_ == DriveState::kOperationEnabled && from != DriveState::kOperationEnabled)
      ax.apply(AxisCommand{turntable::Command::kEnable}, now, axis_);
    if (state_ == DriveState::kQuickStopActive) {
      AxisCommand s{turntable::Command::kStop};
      ax.apply(s, now, axis_);  // 0: the axis's maximum deceleration
    } else if (from == DriveState::kOperationEnabled || from == DriveState::kQuickStopActive) {
      if (state_ != DriveState::kOperationEnabled)
        ax.apply(AxisCommand{turntable::Command::kDisable}, now, axis_);
    }
  }
  if (state_ != DriveState::kOperationEnabled) {
    mode_ = mode;
    return;
  }
  const bool mode_changed = mode != mode_;
  mode_ = mode;
  if ((c & cw::kHalt) && !(prev & cw::kHalt)) {
    AxisCommand s{turntable::Command::kStop};
    s.accel_dps2 = from_inc(profile_deceleration_);
    ax.apply(s, now, axis_);
    return;
  }
  if (c & cw::kHalt) return;
  if ((c & cw::kNewSetPoint) && !(prev & cw::kNewSetPoint)) {
    set_point_ack_ = start_motion(ax, now);
  } else if (!(c & cw::kNewSetPoint)) {
    set_point_ack_ = false;
  }
  if (mode_changed && mode == static_cast<int8_t>(OpMode::kProfileVelocity))
    start_motion(ax, now);  // profile velocity follows its target without a set-point
}

// The object dictionary as the drive answers an upload: index, subindex, size, whether a download
// may write it, and its value now.
CanTableServer::Drive::Lookup CanTableServer::Drive::entry(uint16_t index, uint8_t sub,
                                                           const AxisDynamics& ax) const {
  using Value = uint32_t (*)(const Drive&, const AxisDynamics&);
  struct Object {
    uint16_t index;
    uint8_t sub, size;
    bool writable;
    Value value;
  };
  using D = const Drive&;
  using A = const AxisDynamics&;
  static const Object kDictionary[] = {
      {od::kDeviceType, 0, 4, false, [](D, A) { return 0x00020192u; }},  // CiA 402 servo
      {od::kErrorRegister, 0, 1, false, [](D d, A) { return d.error_code_ ? 1u : 0u; }},
      {od::kIdentity, 1, 4, false, [](D, A) { return 0x00000A7Bu; }},  // vendor: hilbench sim
      {od::kIdentity, 2, 4, false, [](D, A) { return 0x00000402u; }},
      {od::kIdentity, 4, 4, false, [](D d, A) { return static_cast<uint32_t>(1000 + d.id_); }},
      {od::kConsumerHeartbeat, 1, 4, true, [](D d, A) { return d.consumer_; }},
      {od::kProducerHeartbeat, 0, 2, true, [](D d, A) { return uint32_t{d.producer_ms_}; }},
      {od::kErrorCode, 0, 2, false, [](D d, A) { return uint32_t{d.error_code_}; }},
      {od::kControlword, 0, 2, true, [](D d, A) { return uint32_t{d.controlword_}; }},
      {od::kStatusword, 0, 2, false, [](D d, A a) { return uint32_t{d.statusword(a)}; }},
      {od::kModesOfOperation, 0, 1, true,
       [](D d, A) { return uint32_t{static_cast<uint8_t>(d.mode_)}; }},
      {od::kModesDisplay, 0, 1, false,
       [](D d, A) { return uint32_t{static_cast<uint8_t>(d.mode_)}; }},
      {od::kPositionActual, 0, 4, false,
       [](D, A a) { return static_cast<uint32_t>(to_inc(a.position_deg())); }},
      {od::kVelocityActual, 0, 4, false,
       [](D, A a) { return static_cast<uint32_t>(to_inc(a.rate_dps())); }},
      {od::kTargetPosition, 0, 4, true,
       [](D d, A) { return static_cast<uint32_t>(d.target_inc_); }},
      {od::kSoftwareLimit, 1, 4, false,
       [](D, A a) { return static_cast<uint32_t>(to_inc(a.limits().min_deg)); }},
      {od::kSoftwareLimit, 2, 4, false,
       [](D, A a) { return static_cast<uint32_t>(to_inc(a.limits().max_deg)); }},
      {od::kMaxProfileVelocity, 0, 4, false,
       [](D, A a) { return to_uinc(a.limits().max_rate_dps); }},
      {od::kMaxAcceleration, 0, 4, false,
       [](D, A a) { return to_uinc(a.limits().max_accel_dps2); }},
      {od::kProfileVelocity, 0, 4, true, [](D d, A) { return d.profile_velocity_; }},
      {od::kProfileAcceleration, 0, 4, true, [](D d, A) { return d.profile_acceleration_; }},
      {od::kProfileDeceleration, 0, 4, true, [](D d, A) { return d.profile_deceleration_; }},
      {od::kTargetVelocity, 0, 4, true,
       [](D d, A) { return static_cast<uint32_t>(d.target_velocity_); }},
      {od::kSineAmplitude, 0, 4, true,
       [](D d, A) { return static_cast<uint32_t>(d.sine_amplitude_); }},
      {od::kSineFrequency, 0, 4, true, [](D d, A) { return d.sine_frequency_; }},
      {od::kSinePhase, 0, 4, true, [](D d, A) { return static_cast<uint32_t>(d.sine_phase_); }},
      {od::kContinuousAxis, 0, 1, false, [](D, A a) { return a.limits().continuous ? 1u : 0u; }},
  };
  Lookup l;
  for (const Object& o : kDictionary) {
    if (o.index != index) continue;
    l.object = true;
    if (o.sub == sub) {
      l.entry = Entry{o.value(*this, ax), o.size, o.writable};
      break;
    }
  }
  return l;
}

uint32_t CanTableServer::Drive::store(uint16_t index, uint32_t v, AxisDynamics& ax, double now) {
  const AxisLimits& lim = ax.limits();
  const auto too_high = [&](double value, double limit) {
    return value > limit * kIncPerDeg + 0.5;
  };
  switch (index) {
    case od::kConsumerHeartbeat:
      consumer_ = v;
      last_master_hb_s_ = now;
      break;
    case od::kProducerHeartbeat:
      producer_ms_ = static_cast<uint16_t>(v);
      next_hb_s_ = now;
      break;
    case od::kControlword:
      on_controlword(ax, static_cast<uint16_t>(v), mode_, now);
      break;
    case od::kModesOfOperation:
      mode_ = static_cast<int8_t>(v);
      break;
    case od::kTargetPosition:
      target_inc_ = static_cast<int32_t>(v);
      break;
    case od::kProfileVelocity:
      if (too_high(v, lim.max_rate_dps)) return abort_code::kValueTooHigh;
      profile_velocity_ = v;
      break;
    case od::kProfileAcceleration:
    case od::kProfileDeceleration:
      if (too_high(v, lim.max_accel_dps2)) return abort_code::kValueTooHigh;
      (index == od::kProfileAcceleration ? profile_acceleration_ : profile_deceleration_) = v;
      break;
    case od::kTargetVelocity:
      if (too_high(std::abs(static_cast<double>(static_cast<int32_t>(v))), lim.max_rate_dps))
        return abort_code::kValueTooHigh;
      target_velocity_ = static_cast<int32_t>(v);
      break;
    case od::kSineAmplitude:
      if (static_cast<int32_t>(v) < 0) return abort_code::kValueTooLow;
      sine_amplitude_ = static_cast<int32_t>(v);
      break;
    case od::kSineFrequency:
      if (v == 0) return abort_code::kValueTooLow;
      sine_frequency_ = v;
      break;
    case od::kSinePhase:
      sine_phase_ = static_cast<int32_t>(v);
      break;
    default:
      break;
  }
  return 0;
}

void CanTableServer::Drive::on_sdo(AxisDynamics& ax, const can::Frame& f, double now) {
  const auto rq = parse_sdo_request(f);
  const uint16_t index = canopen::get_u16(&f.data[1]);
  const uint8_t sub = f.data[3];
  if (!rq) {
    send(sdo_abort(id_, index, sub, abort_code::kCommandInvalid));
    return;
  }
  const CanFaults& faults = bus_.faults_;
  if (faults.sdo_abort_node.load() == id_ && faults.sdo_abort_index.load() == rq->index) {
    send(sdo_abort(id_, rq->index, rq->sub, faults.sdo_abort_code.load()));
    return;
  }
  const Lookup l = entry(rq->index, sub, ax);
  uint32_t refuse = 0;
  if (!l.object)
    refuse = abort_code::kNoObject;
  else if (!l.entry)
    refuse = abort_code::kNoSubindex;
  else if (rq->upload) {
    send(sdo_upload_reply(id_, rq->index, rq->sub, l.entry->value, l.entry->size));
    return;
  } else if (!l.entry->writable)
    refuse = abort_code::kReadOnly;
  else if (rq->size && rq->size != l.entry->size)
    refuse = abort_code::kLengthMismatch;
  else
    refuse = store(rq->index, rq->value, ax, now);
  send(refuse ? sdo_abort(id_, rq->index, rq->sub, refuse)
              : sdo_download_reply(id_, rq->index, rq->sub));
}

void CanTableServer::Drive::on_rpdo(uint32_t function, AxisDynamics& ax, const can::Frame& f,
                                    double now) {
  if (function == kRpdo1) {
    const auto r1 = decode_rpdo1(f);
    if (!r1) return emcy(0x8210);  // CiA 301: PDO not processed due to length error
    on_controlword(ax, r1->controlword, r1->mode, now);
  } else if (function == kRpdo2) {
    const auto r2 = decode_rpdo2(f);
    if (!r2) return emcy(0x8210);
    target_inc_ = r2->target_inc;
    profile_velocity_ = r2->profile_velocity;
  } else if (function == kRpdo3) {
    const auto r3 = decode_rpdo3(f);
    if (!r3) return emcy(0x8210);
    target_velocity_ = r3->target_velocity;
    profile_acceleration_ = r3->profile_acceleration;
    if (state_ == DriveState::kOperationEnabled &&
        mode_ == static_cast<int8_t>(OpMode::kProfileVelocity) && !(controlword_ & cw::kHalt))
      start_motion(ax, now);
  }
}

void CanTableServer::Drive::on_nmt(NmtCommand c) {
  switch (c) {
    case NmtCommand::kStart:
      nmt_ = NmtState::kOperational;
      break;
    case NmtCommand::kStop:
      nmt_ = NmtState::kStopped;
      break;
    case NmtCommand::kPreOperational:
      nmt_ = NmtState::kPreOperational;
      break;
    case NmtCommand::kResetNode:
    case NmtCommand::kResetCommunication:
      nmt_ = NmtState::kPreOperational;
      send(heartbeat(id_, NmtState::kBootUp));
      break;
  }
}

void CanTableServer::Drive::on_master_heartbeat(double now) {
  last_master_hb_s_ = now;
  watchdog_tripped_ = false;  // the link is back; the axis stays faulted until reset
}

void CanTableServer::Drive::send_tpdos(const AxisDynamics& ax) const {
  send(encode(id_, Tpdo1{statusword(ax), mode_, error_code_}));
  can::Frame t2 = encode(id_, Tpdo2{to_inc(ax.position_deg()), to_inc(ax.rate_dps())});
  if (bus_.faults_.short_tpdo_node.load() == id_) t2.len = 6;  // a fault test: a short TPDO2
  send(t2);
}

void CanTableServer::Drive::tick(AxisDynamics& ax, double now) {
  // Heartbeat consumer: the bench's heartbeat is the drive's watchdog.
  const double consumer_s = s_from_ms(consumer_ & 0xFFFF);
  if (consumer_s > 0 && !watchdog_tripped_ && now - last_master_hb_s_ > consumer_s) {
    watchdog_tripped_ = true;
    ax.fault_stop(turntable::Fault::kWatchdog);
  }
  // A new latched fault: the drive goes to "fault" and says why in an EMCY.
  if (ax.fault() != turntable::Fault::kNone && reported_ != ax.fault()) {
    reported_ = ax.fault();
    state_ = DriveState::kFault;
    emcy(emcy_for_fault(ax.fault()));
  }
  // Quick stop active ends in "switch on disabled" once the axis stands (option code 2).
  if (state_ == DriveState::kQuickStopActive && ax.rate_dps() == 0) {
    state_ = DriveState::kSwitchOnDisabled;
    ax.apply(AxisCommand{turntable::Command::kDisable}, now, axis_);
  }
  if (producer_ms_ > 0 && now >= next_hb_s_) {
    next_hb_s_ = now + s_from_ms(producer_ms_);
    send(heartbeat(id_, nmt_));
  }
}

double CanTableServer::Drive::next_event_s() const {
  double t = core::kNever;
  if (producer_ms_ > 0) t = std::min(t, next_hb_s_);
  const double consumer_s = s_from_ms(consumer_ & 0xFFFF);
  if (consumer_s > 0 && !watchdog_tripped_)
    t = std::min(t, std::nextafter(last_master_hb_s_ + consumer_s, core::kNever));
  return t;
}

CanTableServer::CanTableServer(SimulatedTable& table, std::string ifname,
                               std::array<int, kAxes> node_ids)
    : table_(table), ifname_(std::move(ifname)), node_ids_(node_ids) {}

CanTableServer::~CanTableServer() {
  stop();
}

std::string CanTableServer::uri() const {
  std::string u = "can://" + ifname_ + "?nodes=";
  for (int a = 0; a < kAxes; ++a) {
    if (a) u += ',';
    u += std::to_string(node_ids_[a]);
  }
  return u;
}

void CanTableServer::start() {
  socket_ = std::make_unique<can::Socket>(ifname_, &table_.clock());
  socket_->count_on(can::wire_to_bench(ifname_), can::wire_to_drives(ifname_));
  {
    SimulatedTable::Access acc(table_);
    const double now = table_.clock().now_s();
    for (int a = 0; a < kAxes; ++a) {
      nodes_[a] = std::make_unique<Drive>(*this, node_ids_[a], a, now);
      // A drive powers up in "switch on disabled": the axis holds no torque until enabled.
      acc.axis(a).apply(AxisCommand{turntable::Command::kDisable}, now, a);
    }
  }
  for (auto& n : nodes_) socket_->send(heartbeat(n->id(), NmtState::kBootUp));
  running_ = true;
  thread_ = core::Thread(table_.clock(), "CiA 402 drive simulator", [this] { serve(); });
}

void CanTableServer::stop() {
  if (!running_.exchange(false)) return;
  thread_.join();
  socket_.reset();
}

// The bus's own faults a test injects, then each drive's own time (the table locked).
void CanTableServer::tick(SimulatedTable::Access& acc, double now) {
  const int stuck = faults_.stuck_axis.load();
  if (const int a = faults_.fault_axis.exchange(-1); a >= 0 && a < kAxes)
    acc.axis(a).fault_stop(static_cast<turntable::Fault>(faults_.fault_code.load()));
  if (faults_.bus_off.exchange(false)) {
    try {
      socket_->send_error_frame(CAN_ERR_BUSOFF);
    } catch (const can::CanError&) {  // a test fault that could not be injected: nothing else
    }
  }
  for (auto& d : nodes_) {
    AxisDynamics& ax = acc.axis(d->axis());
    ax.inject_stuck(d->axis() == stuck);
    d->tick(ax, now);
  }
}

// The next instant a drive acts on its own: a heartbeat to produce, a consumer watchdog to trip;
// on a wall clock at least every millisecond, so motion and fault injection are seen.
double CanTableServer::next_event_s() const {
  core::Clock& clock = table_.clock();
  double t = clock.is_virtual() ? core::kNever : clock.now_s() + 0.001;
  for (const auto& d : nodes_) t = std::min(t, d->next_event_s());
  return t;
}

void CanTableServer::dispatch(const can::Frame& f, SimulatedTable::Access& acc, double now) {
  if (f.id == kNmt) {
    if (f.len != 2) return;
    for (auto& d : nodes_)
      if (f.data[1] == 0 || f.data[1] == d->id()) d->on_nmt(static_cast<NmtCommand>(f.data[0]));
    return;
  }
  if (f.id == kSync) {
    for (auto& d : nodes_)
      if (d->operational()) d->send_tpdos(acc.axis(d->axis()));
    return;
  }
  if (f.id == kHeartbeat + kMasterNodeId) {
    for (auto& d : nodes_) d->on_master_heartbeat(now);
    return;
  }
  const uint32_t fn = function_of(f.id);
  const int node_id = node_of(f.id);
  for (auto& d : nodes_) {
    if (d->id() != node_id || faults_.silent_node.load() == d->id()) continue;
    AxisDynamics& ax = acc.axis(d->axis());
    if (fn == kSdoRx) {
      if (!d->stopped()) d->on_sdo(ax, f, now);
    } else if (d->operational() && (fn == kRpdo1 || fn == kRpdo2 || fn == kRpdo3)) {
      d->on_rpdo(fn, ax, f, now);
    }
  }
}

void CanTableServer::serve() {
  while (running_) {
    can::Received r;
    try {
      r = socket_->receive_until(next_event_s());
    } catch (const can::CanError&) {
      break;
    }
    SimulatedTable::Access acc(table_);
    const double now = table_.clock().now_s();
    tick(acc, now);
    if (r.kind != can::Received::Kind::kFrame) continue;
    ++frames_rx_;
    dispatch(r.frame, acc, now);
  }
}

}  // namespace hilbench::turntable
