#include "hilbench/turntable/cia402_sim.hpp"

#include <linux/can/error.h>

#include <cmath>
#include <cstdlib>

#include "hilbench/turntable/canopen.hpp"

namespace hilbench::turntable {

using namespace canopen;

namespace {}  // namespace

// One drive: its NMT and CiA 402 state and the object dictionary entries it keeps; the motion is
// the shared AxisDynamics of its axis.
struct CanTableServer::Node {
  int id = 0;
  int axis = 0;
  NmtState nmt = NmtState::kPreOperational;
  DriveState state = DriveState::kSwitchOnDisabled;
  uint16_t controlword = 0;
  int8_t mode = 0;
  int32_t target_inc = 0;
  uint32_t profile_velocity = 10'000, profile_acceleration = 10'000, profile_deceleration = 0;
  int32_t target_velocity = 0;
  int32_t sine_amplitude = 0, sine_phase = 0;
  uint32_t sine_frequency = 0;
  uint16_t producer_ms = 0;
  uint32_t consumer = 0;  // producer node << 16 | ms
  double last_master_hb_s = 0, next_hb_s = 0;
  bool watchdog_tripped = false;
  bool set_point_ack = false, internal_limit = false;
  uint16_t error_code = 0;
  turntable::Fault reported = turntable::Fault::kNone;
};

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
      nodes_[a] = std::make_unique<Node>();
      nodes_[a]->id = node_ids_[a];
      nodes_[a]->axis = a;
      nodes_[a]->last_master_hb_s = now;
      // A drive powers up in "switch on disabled": the axis holds no torque until enabled.
      acc.axis(a).apply(AxisCommand{turntable::Command::kDisable}, now, a);
    }
  }
  for (auto& n : nodes_) socket_->send(heartbeat(n->id, NmtState::kBootUp));
  running_ = true;
  thread_ = core::Thread(table_.clock(), "CiA 402 drive simulator", [this] { serve(); });
}

void CanTableServer::stop() {
  if (!running_.exchange(false)) return;
  thread_.join();
  socket_.reset();
}

void CanTableServer::serve() {
  auto send = [&](const Node& n, const can::Frame& f) {
    if (faults_.silent_node.load() == n.id) return;
    try {
      socket_->send(f);
      ++frames_tx_;
    } catch (const can::CanError&) {  // a full queue: the frame is lost, as on a real bus
    }
  };
  auto emit_emcy = [&](Node& n, uint16_t code) {
    n.error_code = code;
    send(n, emcy(n.id, Emcy{code, static_cast<uint8_t>(code ? 0x01 : 0x00)}));
  };

  // The statusword as the drive shows it now (the state bits plus the motion bits).
  auto statusword = [&](Node& n, const AxisDynamics& ax) {
    uint16_t s = state_bits(n.state) | sw::kRemote;
    const AxisFlags st = ax.flags();
    if (st.in_position) s |= sw::kTargetReached;
    if (n.mode == static_cast<int8_t>(OpMode::kProfileVelocity) &&
        std::abs(ax.rate_dps() * kIncPerDeg - n.target_velocity) < 1.0)
      s |= sw::kTargetReached;  // profile velocity: the velocity is reached
    if (n.set_point_ack) s |= sw::kSetPointAck;
    if (n.internal_limit) s |= sw::kInternalLimit;
    if (ax.fault() == turntable::Fault::kFollowingError) s |= sw::kFollowingError;
    if (st.moving) s |= 1u << 14;  // manufacturer-specific: moving
    if (st.homed) s |= sw::kHomed;
    return s;
  };

  // Starts what the mode asks for; a refusal sets "internal limit active" and is not acknowledged.
  auto start_motion = [&](Node& n, AxisDynamics& ax, double now) {
    AxisCommand c;
    switch (static_cast<OpMode>(n.mode)) {
      case OpMode::kProfilePosition:
        c = {turntable::Command::kMove, from_inc(n.target_inc), from_inc(n.profile_velocity),
             from_inc(n.profile_acceleration)};
        break;
      case OpMode::kHoming:
        c.command = turntable::Command::kHome;
        break;
      case OpMode::kSine:
        c.command = turntable::Command::kSine;
        c.target_deg = from_inc(n.target_inc);
        c.amplitude_deg = from_inc(n.sine_amplitude);
        c.frequency_hz = from_inc(n.sine_frequency);
        c.phase_deg = from_inc(n.sine_phase);
        break;
      case OpMode::kProfileVelocity:
        c = {turntable::Command::kRate, 0, from_inc(n.target_velocity),
             from_inc(n.profile_acceleration)};
        break;
      default:
        n.internal_limit = true;
        return false;
    }
    const bool ok = !ax.apply(c, now, n.axis);
    n.internal_limit = !ok;
    return ok;
  };

  auto on_controlword = [&](Node& n, AxisDynamics& ax, uint16_t c, int8_t mode, double now) {
    const uint16_t prev = n.controlword;
    n.controlword = c;
    if (auto next = next_state(n.state, c, prev)) {
      const DriveState from = n.state;
      n.state = *next;
      if (from == DriveState::kFault) {
        ax.apply(AxisCommand{turntable::Command::kFaultReset}, now, n.axis);
        if (ax.fault() != turntable::Fault::kNone) {
          n.state = DriveState::kFault;  // still moving or still faulty: stays in fault
        } else {
          n.reported = turntable::Fault::kNone;
          emit_emcy(n, 0x0000);  // error reset
        }
      }
      if (n.state == DriveState::kOperationEnabled && from != DriveState::kOperationEnabled)
        ax.apply(AxisCommand{turntable::Command::kEnable}, now, n.axis);
      if (n.state == DriveState::kQuickStopActive) {
        AxisCommand s{turntable::Command::kStop};
        ax.apply(s, now, n.axis);  // 0: the axis's maximum deceleration
      } else if (from == DriveState::kOperationEnabled || from == DriveState::kQuickStopActive) {
        if (n.state != DriveState::kOperationEnabled)
          ax.apply(AxisCommand{turntable::Command::kDisable}, now, n.axis);
      }
    }
    if (n.state != DriveState::kOperationEnabled) {
      n.mode = mode;
      return;
    }
    const bool mode_changed = mode != n.mode;
    n.mode = mode;
    if ((c & cw::kHalt) && !(prev & cw::kHalt)) {
      AxisCommand s{turntable::Command::kStop};
      s.accel_dps2 = from_inc(n.profile_deceleration);
      ax.apply(s, now, n.axis);
      return;
    }
    if (c & cw::kHalt) return;
    if ((c & cw::kNewSetPoint) && !(prev & cw::kNewSetPoint)) {
      n.set_point_ack = start_motion(n, ax, now);
    } else if (!(c & cw::kNewSetPoint)) {
      n.set_point_ack = false;
    }
    if (mode_changed && mode == static_cast<int8_t>(OpMode::kProfileVelocity))
      start_motion(n, ax, now);  // profile velocity follows its target without a set-point
  };

  auto on_sdo = [&](Node& n, AxisDynamics& ax, const can::Frame& f, double now) {
    const auto rq = parse_sdo_request(f);
    const uint16_t index = canopen::get_u16(&f.data[1]);
    const uint8_t sub = f.data[3];
    if (!rq) {
      send(n, sdo_abort(n.id, index, sub, abort_code::kCommandInvalid));
      return;
    }
    if (faults_.sdo_abort_node.load() == n.id && faults_.sdo_abort_index.load() == rq->index) {
      send(n, sdo_abort(n.id, rq->index, rq->sub, faults_.sdo_abort_code.load()));
      return;
    }
    const AxisLimits& lim = ax.limits();
    struct Entry {
      uint32_t value;
      uint8_t size;
      bool writable;
    };
    std::optional<Entry> e;
    const uint16_t sw_now = statusword(n, ax);
    switch (rq->index) {
      case od::kDeviceType:
        if (sub == 0) e = Entry{0x00020192, 4, false};
        break;  // CiA 402 servo
      case od::kErrorRegister:
        if (sub == 0) e = Entry{n.error_code ? 1u : 0u, 1, false};
        break;
      case od::kIdentity:
        if (sub == 1) e = Entry{0x00000A7B, 4, false};  // vendor: hilbench simulator
        if (sub == 2) e = Entry{0x00000402, 4, false};
        if (sub == 4) e = Entry{static_cast<uint32_t>(1000 + n.id), 4, false};
        break;
      case od::kConsumerHeartbeat:
        if (sub == 1) e = Entry{n.consumer, 4, true};
        break;
      case od::kProducerHeartbeat:
        if (sub == 0) e = Entry{n.producer_ms, 2, true};
        break;
      case od::kErrorCode:
        if (sub == 0) e = Entry{n.error_code, 2, false};
        break;
      case od::kControlword:
        if (sub == 0) e = Entry{n.controlword, 2, true};
        break;
      case od::kStatusword:
        if (sub == 0) e = Entry{sw_now, 2, false};
        break;
      case od::kModesOfOperation:
      case od::kModesDisplay:
        if (sub == 0)
          e = Entry{static_cast<uint8_t>(n.mode), 1, rq->index == od::kModesOfOperation};
        break;
      case od::kPositionActual:
        if (sub == 0) e = Entry{static_cast<uint32_t>(to_inc(ax.position_deg())), 4, false};
        break;
      case od::kVelocityActual:
        if (sub == 0) e = Entry{static_cast<uint32_t>(to_inc(ax.rate_dps())), 4, false};
        break;
      case od::kTargetPosition:
        if (sub == 0) e = Entry{static_cast<uint32_t>(n.target_inc), 4, true};
        break;
      case od::kSoftwareLimit:
        if (sub == 1) e = Entry{static_cast<uint32_t>(to_inc(lim.min_deg)), 4, false};
        if (sub == 2) e = Entry{static_cast<uint32_t>(to_inc(lim.max_deg)), 4, false};
        break;
      case od::kMaxProfileVelocity:
        if (sub == 0) e = Entry{to_uinc(lim.max_rate_dps), 4, false};
        break;
      case od::kMaxAcceleration:
        if (sub == 0) e = Entry{to_uinc(lim.max_accel_dps2), 4, false};
        break;
      case od::kProfileVelocity:
        if (sub == 0) e = Entry{n.profile_velocity, 4, true};
        break;
      case od::kProfileAcceleration:
        if (sub == 0) e = Entry{n.profile_acceleration, 4, true};
        break;
      case od::kProfileDeceleration:
        if (sub == 0) e = Entry{n.profile_deceleration, 4, true};
        break;
      case od::kTargetVelocity:
        if (sub == 0) e = Entry{static_cast<uint32_t>(n.target_velocity), 4, true};
        break;
      case od::kSineAmplitude:
        if (sub == 0) e = Entry{static_cast<uint32_t>(n.sine_amplitude), 4, true};
        break;
      case od::kSineFrequency:
        if (sub == 0) e = Entry{n.sine_frequency, 4, true};
        break;
      case od::kSinePhase:
        if (sub == 0) e = Entry{static_cast<uint32_t>(n.sine_phase), 4, true};
        break;
      case od::kContinuousAxis:
        if (sub == 0) e = Entry{lim.continuous ? 1u : 0u, 1, false};
        break;
      default:
        send(n, sdo_abort(n.id, rq->index, rq->sub, abort_code::kNoObject));
        return;
    }
    if (!e) {
      send(n, sdo_abort(n.id, rq->index, rq->sub, abort_code::kNoSubindex));
      return;
    }
    if (rq->upload) {
      send(n, sdo_upload_reply(n.id, rq->index, rq->sub, e->value, e->size));
      return;
    }
    if (!e->writable) {
      send(n, sdo_abort(n.id, rq->index, rq->sub, abort_code::kReadOnly));
      return;
    }
    if (rq->size && rq->size != e->size) {
      send(n, sdo_abort(n.id, rq->index, rq->sub, abort_code::kLengthMismatch));
      return;
    }
    const uint32_t v = rq->value;
    const auto too_high = [&](double value, double limit) {
      return value > limit * kIncPerDeg + 0.5;
    };
    uint32_t refuse = 0;
    switch (rq->index) {
      case od::kConsumerHeartbeat:
        n.consumer = v;
        n.last_master_hb_s = now;
        break;
      case od::kProducerHeartbeat:
        n.producer_ms = static_cast<uint16_t>(v);
        n.next_hb_s = now;
        break;
      case od::kControlword:
        on_controlword(n, ax, static_cast<uint16_t>(v), n.mode, now);
        break;
      case od::kModesOfOperation:
        n.mode = static_cast<int8_t>(v);
        break;
      case od::kTargetPosition:
        n.target_inc = static_cast<int32_t>(v);
        break;
      case od::kProfileVelocity:
        if (too_high(v, lim.max_rate_dps))
          refuse = abort_code::kValueTooHigh;
        else
          n.profile_velocity = v;
        break;
      case od::kProfileAcceleration:
      case od::kProfileDeceleration:
        if (too_high(v, lim.max_accel_dps2))
          refuse = abort_code::kValueTooHigh;
        else
          (rq->index == od::kProfileAcceleration ? n.profile_acceleration
                                                 : n.profile_deceleration) = v;
        break;
      case od::kTargetVelocity:
        if (too_high(std::abs(static_cast<double>(static_cast<int32_t>(v))), lim.max_rate_dps))
          refuse = abort_code::kValueTooHigh;
        else
          n.target_velocity = static_cast<int32_t>(v);
        break;
      case od::kSineAmplitude:
        if (static_cast<int32_t>(v) < 0)
          refuse = abort_code::kValueTooLow;
        else
          n.sine_amplitude = static_cast<int32_t>(v);
        break;
      case od::kSineFrequency:
        if (v == 0)
          refuse = abort_code::kValueTooLow;
        else
          n.sine_frequency = v;
        break;
      case od::kSinePhase:
        n.sine_phase = static_cast<int32_t>(v);
        break;
      default:
        break;
    }
    send(n, refuse ? sdo_abort(n.id, rq->index, rq->sub, refuse)
                   : sdo_download_reply(n.id, rq->index, rq->sub));
  };

  auto send_tpdos = [&](Node& n, AxisDynamics& ax) {
    send(n, encode(n.id, Tpdo1{statusword(n, ax), n.mode, n.error_code}));
    can::Frame t2 = encode(n.id, Tpdo2{to_inc(ax.position_deg()), to_inc(ax.rate_dps())});
    if (faults_.short_tpdo_node.load() == n.id) t2.len = 6;  // a fault test: a short TPDO2
    send(n, t2);
  };

  auto tick = [&](SimulatedTable::Access& acc, double now) {
    const int stuck = faults_.stuck_axis.load();
    if (const int a = faults_.fault_axis.exchange(-1); a >= 0 && a < kAxes)
      acc.axis(a).fault_stop(static_cast<turntable::Fault>(faults_.fault_code.load()));
    if (faults_.bus_off.exchange(false)) {
      try {
        socket_->send_error_frame(CAN_ERR_BUSOFF);
      } catch (const can::CanError&) {  // a test fault that could not be injected: nothing else
      }
    }
    for (auto& np : nodes_) {
      Node& n = *np;
      AxisDynamics& ax = acc.axis(n.axis);
      ax.inject_stuck(n.axis == stuck);
      // Heartbeat consumer: the bench's heartbeat is the drive's watchdog.
      const double consumer_s = s_from_ms(n.consumer & 0xFFFF);
      if (consumer_s > 0 && !n.watchdog_tripped && now - n.last_master_hb_s > consumer_s) {
        n.watchdog_tripped = true;
        ax.fault_stop(turntable::Fault::kWatchdog);
      }
      // A new latched fault: the drive goes to "fault" and says why in an EMCY.
      if (ax.fault() != turntable::Fault::kNone && n.reported != ax.fault()) {
        n.reported = ax.fault();
        n.state = DriveState::kFault;
        emit_emcy(n, emcy_for_fault(ax.fault()));
      }
      // Quick stop active ends in "switch on disabled" once the axis stands (option code 2).
      if (n.state == DriveState::kQuickStopActive && ax.rate_dps() == 0) {
        n.state = DriveState::kSwitchOnDisabled;
        ax.apply(AxisCommand{turntable::Command::kDisable}, now, n.axis);
      }
      if (n.producer_ms > 0 && now >= n.next_hb_s) {
        n.next_hb_s = now + s_from_ms(n.producer_ms);
        send(n, heartbeat(n.id, n.nmt));
      }
    }
  };

  // The next instant a drive acts on its own: a heartbeat to produce, a consumer watchdog to trip;
  // on a wall clock at least every millisecond, so motion and fault injection are seen.
  core::Clock& clock = table_.clock();
  auto next_event_s = [&] {
    double t = clock.is_virtual() ? core::kNever : clock.now_s() + 0.001;
    for (const auto& np : nodes_) {
      const Node& n = *np;
      if (n.producer_ms > 0) t = std::min(t, n.next_hb_s);
      const double consumer_s = s_from_ms(n.consumer & 0xFFFF);
      if (consumer_s > 0 && !n.watchdog_tripped)
        t = std::min(t, std::nextafter(n.last_master_hb_s + consumer_s, core::kNever));
    }
    return t;
  };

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
    const can::Frame& f = r.frame;
    const uint32_t fn = function_of(f.id);
    const int node_id = node_of(f.id);
    if (f.id == kNmt) {
      if (f.len != 2) continue;
      for (auto& np : nodes_) {
        Node& n = *np;
        if (f.data[1] != 0 && f.data[1] != n.id) continue;
        switch (static_cast<NmtCommand>(f.data[0])) {
          case NmtCommand::kStart:
            n.nmt = NmtState::kOperational;
            break;
          case NmtCommand::kStop:
            n.nmt = NmtState::kStopped;
            break;
          case NmtCommand::kPreOperational:
            n.nmt = NmtState::kPreOperational;
            break;
          case NmtCommand::kResetNode:
          case NmtCommand::kResetCommunication:
            n.nmt = NmtState::kPreOperational;
            send(n, heartbeat(n.id, NmtState::kBootUp));
            break;
        }
      }
      continue;
    }
    if (f.id == kSync) {
      for (auto& np : nodes_)
        if (np->nmt == NmtState::kOperational) send_tpdos(*np, acc.axis(np->axis));
      continue;
    }
    if (f.id == kHeartbeat + kMasterNodeId) {
      for (auto& np : nodes_) {
        np->last_master_hb_s = now;
        np->watchdog_tripped = false;  // the link is back; the axis stays faulted until reset
      }
      continue;
    }
    for (auto& np : nodes_) {
      Node& n = *np;
      if (n.id != node_id || faults_.silent_node.load() == n.id) continue;
      AxisDynamics& ax = acc.axis(n.axis);
      if (fn == kSdoRx) {
        if (n.nmt != NmtState::kStopped) on_sdo(n, ax, f, now);
        continue;
      }
      if (n.nmt != NmtState::kOperational) continue;
      if (fn != kRpdo1 && fn != kRpdo2 && fn != kRpdo3) continue;
      const auto r1 = decode_rpdo1(f);
      const auto r2 = decode_rpdo2(f);
      const auto r3 = decode_rpdo3(f);
      if (fn == kRpdo1 ? !r1 : fn == kRpdo2 ? !r2 : !r3) {
        emit_emcy(n, 0x8210);  // CiA 301: PDO not processed due to length error
        continue;
      }
      if (fn == kRpdo1) {
        on_controlword(n, ax, r1->controlword, r1->mode, now);
      } else if (fn == kRpdo2) {
        n.target_inc = r2->target_inc;
        n.profile_velocity = r2->profile_velocity;
      } else {
        n.target_velocity = r3->target_velocity;
        n.profile_acceleration = r3->profile_acceleration;
        if (n.state == DriveState::kOperationEnabled &&
            n.mode == static_cast<int8_t>(OpMode::kProfileVelocity) && !(n.controlword & cw::kHalt))
          start_motion(n, ax, now);
      }
    }
  }
}

}  // namespace hilbench::turntable
