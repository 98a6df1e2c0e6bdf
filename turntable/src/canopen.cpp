#include "hilbench/turntable/canopen.hpp"
#include "hilbench/core/lookup.hpp"

#include <cstdio>
#include <stdexcept>

namespace hilbench::turntable::canopen {

namespace {
can::Frame make(uint32_t id, uint8_t len) {
  can::Frame f;
  f.id = id;
  f.len = len;
  return f;
}
}  // namespace

std::string hex(uint32_t v, int digits) {
  char b[16];
  std::snprintf(b, sizeof b, "0x%0*X", digits, v);
  return b;
}

constexpr std::pair<NmtState, const char*> kNmtStateNames[] = {
    {NmtState::kBootUp, "boot-up"},
    {NmtState::kStopped, "stopped"},
    {NmtState::kOperational, "operational"},
    {NmtState::kPreOperational, "pre-operational"}};

const char* nmt_state_name(uint8_t state) {
  return core::lookup(kNmtStateNames, static_cast<NmtState>(state & 0x7F), "unknown NMT state");
}

can::Frame nmt(NmtCommand cmd, int node) {
  can::Frame f = make(kNmt, 2);
  f.data[0] = static_cast<uint8_t>(cmd);
  f.data[1] = static_cast<uint8_t>(node);
  return f;
}

can::Frame heartbeat(int node, NmtState state) {
  can::Frame f = make(kHeartbeat + static_cast<uint32_t>(node), 1);
  f.data[0] = static_cast<uint8_t>(state);
  return f;
}

can::Frame sync() {
  return make(kSync, 0);
}

std::string object_name(uint16_t index, uint8_t sub) {
  const char* name = "object";
  switch (index) {
    case od::kDeviceType:
      name = "device type";
      break;
    case od::kErrorRegister:
      name = "error register";
      break;
    case od::kConsumerHeartbeat:
      name = "consumer heartbeat time";
      break;
    case od::kProducerHeartbeat:
      name = "producer heartbeat time";
      break;
    case od::kIdentity:
      name = "identity";
      break;
    case od::kErrorCode:
      name = "error code";
      break;
    case od::kControlword:
      name = "controlword";
      break;
    case od::kStatusword:
      name = "statusword";
      break;
    case od::kModesOfOperation:
      name = "modes of operation";
      break;
    case od::kModesDisplay:
      name = "modes of operation display";
      break;
    case od::kPositionActual:
      name = "position actual value";
      break;
    case od::kVelocityActual:
      name = "velocity actual value";
      break;
    case od::kTargetPosition:
      name = "target position";
      break;
    case od::kSoftwareLimit:
      name = sub == 1 ? "software position limit min" : "software position limit max";
      break;
    case od::kMaxProfileVelocity:
      name = "max profile velocity";
      break;
    case od::kProfileVelocity:
      name = "profile velocity";
      break;
    case od::kProfileAcceleration:
      name = "profile acceleration";
      break;
    case od::kProfileDeceleration:
      name = "profile deceleration";
      break;
    case od::kMaxAcceleration:
      name = "max acceleration";
      break;
    case od::kTargetVelocity:
      name = "target velocity";
      break;
    case od::kSineAmplitude:
      name = "sine amplitude";
      break;
    case od::kSineFrequency:
      name = "sine frequency";
      break;
    case od::kSinePhase:
      name = "sine phase";
      break;
    case od::kContinuousAxis:
      name = "continuous axis";
      break;
    default:
      break;
  }
  return hex(index, 4) + ":" + hex(sub, 2).substr(2) + " " + name;
}

constexpr std::pair<OpMode, const char*> kOpModeNames[] = {
    {OpMode::kNone, "no mode"},
    {OpMode::kProfilePosition, "profile position"},
    {OpMode::kProfileVelocity, "profile velocity"},
    {OpMode::kHoming, "homing"},
    {OpMode::kSine, "sine (manufacturer-specific)"}};

const char* mode_name(int8_t mode) {
  return core::lookup(kOpModeNames, static_cast<OpMode>(mode), "unsupported mode");
}

const ModeMapping* mapping_of(int8_t op_mode) {
  for (const ModeMapping& m : kModeMappings)
    if (static_cast<int8_t>(m.op_mode) == op_mode) return &m;
  return nullptr;
}

OpMode op_mode_for(turntable::Command command) {
  for (const ModeMapping& m : kModeMappings)
    if (m.command == command) return m.op_mode;
  throw std::logic_error("no CiA 402 mode of operation starts this command");
}

turntable::Mode axis_mode_of(int8_t op_mode) {
  const ModeMapping* m = mapping_of(op_mode);
  return m ? m->axis_mode : turntable::Mode::kIdle;
}

DriveState drive_state(uint16_t s) {
  if ((s & 0x4F) == 0x00) return DriveState::kNotReadyToSwitchOn;
  if ((s & 0x4F) == 0x40) return DriveState::kSwitchOnDisabled;
  if ((s & 0x6F) == 0x21) return DriveState::kReadyToSwitchOn;
  if ((s & 0x6F) == 0x23) return DriveState::kSwitchedOn;
  if ((s & 0x6F) == 0x27) return DriveState::kOperationEnabled;
  if ((s & 0x6F) == 0x07) return DriveState::kQuickStopActive;
  if ((s & 0x4F) == 0x0F) return DriveState::kFaultReactionActive;
  if ((s & 0x4F) == 0x08) return DriveState::kFault;
  return DriveState::kNotReadyToSwitchOn;
}

constexpr const char* const kDriveStateNames[] = {
    "not ready to switch on", "switch on disabled", "ready to switch on",    "switched on",
    "operation enabled",      "quick stop active",  "fault reaction active", "fault"};
static_assert(std::size(kDriveStateNames) == static_cast<size_t>(DriveState::kFault) + 1,
              "one entry per enumerator");

const char* drive_state_name(DriveState s) {
  return core::at(kDriveStateNames, s, "?");
}

constexpr uint16_t kDriveStateBits[] = {
    0x0000, 0x0040, 0x0031 /* voltage enabled, bit 4 */, 0x0033, 0x0037, 0x0017, 0x001F, 0x0008};
static_assert(std::size(kDriveStateBits) == static_cast<size_t>(DriveState::kFault) + 1,
              "one entry per enumerator");

uint16_t state_bits(DriveState s) {
  return core::at(kDriveStateBits, s, uint16_t{0});
}

std::optional<DriveState> next_state(DriveState from, uint16_t c, uint16_t previous) {
  using S = DriveState;
  const bool fault_reset_edge = (c & cw::kFaultReset) && !(previous & cw::kFaultReset);
  const bool shutdown = (c & 0x87) == 0x06;
  const bool switch_on = (c & 0x8F) == 0x07;
  const bool enable_op = (c & 0x8F) == 0x0F;
  const bool disable_voltage = (c & 0x82) == 0x00;
  const bool quick_stop = (c & 0x86) == 0x02;
  switch (from) {
    case S::kFault:
      if (fault_reset_edge) return S::kSwitchOnDisabled;
      return std::nullopt;
    case S::kSwitchOnDisabled:
      if (shutdown) return S::kReadyToSwitchOn;
      return std::nullopt;
    case S::kReadyToSwitchOn:
      if (enable_op) return S::kOperationEnabled;  // transitions 3 and 4 at once
      if (switch_on) return S::kSwitchedOn;
      if (disable_voltage || quick_stop) return S::kSwitchOnDisabled;
      return std::nullopt;
    case S::kSwitchedOn:
      if (enable_op) return S::kOperationEnabled;
      if (shutdown) return S::kReadyToSwitchOn;
      if (disable_voltage || quick_stop) return S::kSwitchOnDisabled;
      return std::nullopt;
    case S::kOperationEnabled:
      if (switch_on) return S::kSwitchedOn;
      if (shutdown) return S::kReadyToSwitchOn;
      if (disable_voltage) return S::kSwitchOnDisabled;
      if (quick_stop) return S::kQuickStopActive;
      return std::nullopt;
    case S::kQuickStopActive:
      if (disable_voltage) return S::kSwitchOnDisabled;
      if (enable_op) return S::kOperationEnabled;
      return std::nullopt;
    case S::kNotReadyToSwitchOn:
    case S::kFaultReactionActive:
      return std::nullopt;  // left automatically, never by a controlword
  }
  return std::nullopt;
}

// ---- SDO ----
// Command byte: ccs/scs in bits 7..5, n (unused bytes) in 3..2, e (expedited) bit 1, s (size) bit
// 0.
can::Frame sdo_upload(int node, uint16_t index, uint8_t sub) {
  can::Frame f = make(kSdoRx + static_cast<uint32_t>(node), 8);
  f.data[0] = 0x40;
  put_u16(&f.data[1], index);
  f.data[3] = sub;
  return f;
}

namespace {
uint8_t expedited_byte(uint8_t specifier, uint8_t size) {
  const uint8_t n = static_cast<uint8_t>(4 - size);
  return static_cast<uint8_t>(specifier | (n << 2) | 0x03);
}
}  // namespace

can::Frame sdo_download(int node, uint16_t index, uint8_t sub, uint32_t value, uint8_t size) {
  can::Frame f = make(kSdoRx + static_cast<uint32_t>(node), 8);
  f.data[0] = expedited_byte(0x20, size);
  put_u16(&f.data[1], index);
  f.data[3] = sub;
  put_u32(&f.data[4], size == 4 ? value : value & ((1u << (8 * size)) - 1));
  return f;
}

can::Frame sdo_upload_reply(int node, uint16_t index, uint8_t sub, uint32_t value, uint8_t size) {
  can::Frame f = make(kSdoTx + static_cast<uint32_t>(node), 8);
  f.data[0] = expedited_byte(0x40, size);
  put_u16(&f.data[1], index);
  f.data[3] = sub;
  put_u32(&f.data[4], size == 4 ? value : value & ((1u << (8 * size)) - 1));
  return f;
}

can::Frame sdo_download_reply(int node, uint16_t index, uint8_t sub) {
  can::Frame f = make(kSdoTx + static_cast<uint32_t>(node), 8);
  f.data[0] = 0x60;
  put_u16(&f.data[1], index);
  f.data[3] = sub;
  return f;
}

can::Frame sdo_abort(int node, uint16_t index, uint8_t sub, uint32_t code, bool from_server) {
  can::Frame f = make((from_server ? kSdoTx : kSdoRx) + static_cast<uint32_t>(node), 8);
  f.data[0] = 0x80;
  put_u16(&f.data[1], index);
  f.data[3] = sub;
  put_u32(&f.data[4], code);
  return f;
}

std::optional<SdoRequest> parse_sdo_request(const can::Frame& f) {
  if (f.len != 8) return std::nullopt;  // CiA 301: SDO frames always carry 8 bytes
  SdoRequest r;
  r.index = get_u16(&f.data[1]);
  r.sub = f.data[3];
  const uint8_t ccs = f.data[0] >> 5;
  if (ccs == 2) {
    r.upload = true;
    return r;
  }
  if (ccs == 1 && (f.data[0] & 0x02)) {  // expedited download
    r.size = (f.data[0] & 0x01) ? static_cast<uint8_t>(4 - ((f.data[0] >> 2) & 0x03)) : 0;
    r.value = get_u32(&f.data[4]);
    if (r.size && r.size < 4) r.value &= (1u << (8 * r.size)) - 1;
    return r;
  }
  return std::nullopt;
}

std::optional<SdoReply> parse_sdo_reply(const can::Frame& f) {
  if (f.len != 8) return std::nullopt;
  SdoReply r;
  r.index = get_u16(&f.data[1]);
  r.sub = f.data[3];
  const uint8_t scs = f.data[0] >> 5;
  if (f.data[0] == 0x80) {
    r.kind = SdoReply::Kind::kAbort;
    r.value = get_u32(&f.data[4]);
    return r;
  }
  if (scs == 3) {
    r.kind = SdoReply::Kind::kDownloaded;
    return r;
  }
  if (scs == 2 && (f.data[0] & 0x02)) {
    r.kind = SdoReply::Kind::kUploaded;
    r.size = (f.data[0] & 0x01) ? static_cast<uint8_t>(4 - ((f.data[0] >> 2) & 0x03)) : 4;
    r.value = get_u32(&f.data[4]);
    if (r.size < 4) r.value &= (1u << (8 * r.size)) - 1;
    return r;
  }
  return std::nullopt;  // segmented transfers are not used by this bench
}

constexpr std::pair<uint32_t, const char*> kSdoAbortNames[] = {
    {0x05030000, "toggle bit not alternated"},
    {0x05040000, "SDO protocol timed out"},
    {0x05040001, "client/server command specifier not valid or unknown"},
    {0x05040005, "out of memory"},
    {0x06010000, "unsupported access to an object"},
    {0x06010001, "attempt to read a write only object"},
    {0x06010002, "attempt to write a read only object"},
    {0x06020000, "object does not exist in the object dictionary"},
    {0x06040041, "object cannot be mapped to the PDO"},
    {0x06040043, "general parameter incompatibility"},
    {0x06060000, "access failed due to a hardware error"},
    {0x06070010, "data type does not match, length of service parameter does not match"},
    {0x06090011, "sub-index does not exist"},
    {0x06090030, "invalid value for parameter (download only)"},
    {0x06090031, "value of parameter written too high (download only)"},
    {0x06090032, "value of parameter written too low (download only)"},
    {0x08000000, "general error"},
    {0x08000020, "data cannot be transferred or stored to the application"},
    {0x08000021, "data cannot be transferred or stored because of local control"},
    {0x08000022, "data cannot be transferred or stored because of the present device state"}};

const char* sdo_abort_name(uint32_t code) {
  return core::lookup(kSdoAbortNames, code, "unknown abort code");
}

// ---- EMCY ----
can::Frame emcy(int node, const Emcy& e) {
  can::Frame f = make(kEmcy + static_cast<uint32_t>(node), 8);
  put_u16(&f.data[0], e.code);
  f.data[2] = e.error_register;
  return f;
}

std::optional<Emcy> parse_emcy(const can::Frame& f) {
  if (f.len != 8) return std::nullopt;
  return Emcy{get_u16(&f.data[0]), f.data[2]};
}

constexpr std::pair<uint16_t, const char*> kEmcyNames[] = {
    {0x0000, "error reset or no error"},
    {0x8130, "life guard error or heartbeat error"},
    {0x8611, "following error"},
    {0x8612, "reference limit"},
    {0x8400, "velocity speed controller"},
    {0x8100, "communication"},
    {0xFF05, "emergency stop (device specific)"},
    {0xFF07, "axis not enabled (device specific)"}};

const char* emcy_name(uint16_t code) {
  if (const char* name = core::lookup(kEmcyNames, code, static_cast<const char*>(nullptr)))
    return name;
  if ((code & 0xFF00) == 0xFF00) return "device specific";
  if ((code & 0xF000) == 0x8000) return "monitoring";
  return "generic error";
}

constexpr uint16_t kFaultEmcy[] = {0x0000, 0x8612, 0x8400, 0xFF03, 0x8130,
                                   0xFF05, 0x8611, 0xFF07, 0xFF08};
static_assert(std::size(kFaultEmcy) == static_cast<size_t>(turntable::Fault::kDriveError) + 1,
              "one entry per enumerator");

uint16_t emcy_for_fault(turntable::Fault f) {
  return core::at(kFaultEmcy, f, uint16_t{0xFF00});
}

turntable::Fault fault_for_emcy(uint16_t code) {
  return core::index_of<turntable::Fault>(kFaultEmcy, code).value_or(turntable::Fault::kDriveError);
}

namespace {
can::Frame frame(uint32_t function, int node, uint8_t len) {
  can::Frame f;
  f.id = function + static_cast<uint32_t>(node);
  f.len = len;
  return f;
}
can::Frame pair(uint32_t function, int node, uint32_t first, uint32_t second) {
  can::Frame f = frame(function, node, 8);
  put_u32(&f.data[0], first);
  put_u32(&f.data[4], second);
  return f;
}
}  // namespace

can::Frame encode(int node, const Tpdo1& p) {
  can::Frame f = frame(kTpdo1, node, kTpdo1Len);
  put_u16(&f.data[0], p.statusword);
  f.data[2] = static_cast<uint8_t>(p.mode);
  put_u16(&f.data[3], p.error_code);
  return f;
}
can::Frame encode(int node, const Tpdo2& p) {
  return pair(kTpdo2, node, static_cast<uint32_t>(p.position_inc),
              static_cast<uint32_t>(p.velocity_inc));
}
can::Frame encode(int node, const Rpdo1& p) {
  can::Frame f = frame(kRpdo1, node, kRpdo1Len);
  put_u16(&f.data[0], p.controlword);
  f.data[2] = static_cast<uint8_t>(p.mode);
  return f;
}
can::Frame encode(int node, const Rpdo2& p) {
  return pair(kRpdo2, node, static_cast<uint32_t>(p.target_inc), p.profile_velocity);
}
can::Frame encode(int node, const Rpdo3& p) {
  return pair(kRpdo3, node, static_cast<uint32_t>(p.target_velocity), p.profile_acceleration);
}

std::optional<Tpdo1> decode_tpdo1(const can::Frame& f) {
  if (f.len != kTpdo1Len) return std::nullopt;
  return Tpdo1{get_u16(&f.data[0]), static_cast<int8_t>(f.data[2]), get_u16(&f.data[3])};
}
std::optional<Tpdo2> decode_tpdo2(const can::Frame& f) {
  if (f.len != kTpdo2Len) return std::nullopt;
  return Tpdo2{static_cast<int32_t>(get_u32(&f.data[0])),
               static_cast<int32_t>(get_u32(&f.data[4]))};
}
std::optional<Rpdo1> decode_rpdo1(const can::Frame& f) {
  if (f.len != kRpdo1Len) return std::nullopt;
  return Rpdo1{get_u16(&f.data[0]), static_cast<int8_t>(f.data[2])};
}
std::optional<Rpdo2> decode_rpdo2(const can::Frame& f) {
  if (f.len != kRpdo2Len) return std::nullopt;
  return Rpdo2{static_cast<int32_t>(get_u32(&f.data[0])), get_u32(&f.data[4])};
}
std::optional<Rpdo3> decode_rpdo3(const can::Frame& f) {
  if (f.len != kRpdo3Len) return std::nullopt;
  return Rpdo3{static_cast<int32_t>(get_u32(&f.data[0])), get_u32(&f.data[4])};
}

const char* pdo_objects(uint32_t function) {
  switch (function) {
    case kTpdo1:
      return "0x6041 statusword, 0x6061 modes display, 0x603F error code";
    case kTpdo2:
      return "0x6064 position actual value, 0x606C velocity actual value";
    case kRpdo1:
      return "0x6040 controlword, 0x6060 modes of operation";
    case kRpdo2:
      return "0x607A target position, 0x6081 profile velocity";
    case kRpdo3:
      return "0x60FF target velocity, 0x6083 profile acceleration";
    default:
      return "no PDO";
  }
}

}  // namespace hilbench::turntable::canopen
