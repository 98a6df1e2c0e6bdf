#pragma once
// CANopen (CiA 301) and the CiA 402 drive profile, framed here in one place: no CANopen library is
// packaged in Debian 12. Both the bench's client and the simulated drives include this header, and
// turntable/CANOPEN.md documents it for third parties (can-utils, a real drive's manual).
//
// Scope: NMT, SYNC, EMCY, heartbeat, expedited SDO, and the fixed PDO mapping below. Units on the
// wire: 1 increment = 1 mdeg, velocities mdeg/s, accelerations mdeg/s^2.
#include <cmath>
#include <cstdint>
#include <optional>
#include <string>

#include "hilbench/turntable/can.hpp"
#include "hilbench/turntable/registers.hpp"

namespace hilbench::turntable::canopen {

// ---- COB-IDs: function code + node ID (CiA 301 predefined connection set) ----
inline constexpr uint32_t kNmt = 0x000;
inline constexpr uint32_t kSync = 0x080;
inline constexpr uint32_t kEmcy = 0x080;       // + node
inline constexpr uint32_t kTpdo1 = 0x180;      // + node: statusword, mode display, error code
inline constexpr uint32_t kRpdo1 = 0x200;      // + node: controlword, modes of operation
inline constexpr uint32_t kTpdo2 = 0x280;      // + node: position actual, velocity actual
inline constexpr uint32_t kRpdo2 = 0x300;      // + node: target position, profile velocity
inline constexpr uint32_t kRpdo3 = 0x400;      // + node: target velocity, profile acceleration
inline constexpr uint32_t kSdoTx = 0x580;      // + node: server -> client
inline constexpr uint32_t kSdoRx = 0x600;      // + node: client -> server
inline constexpr uint32_t kHeartbeat = 0x700;  // + node
/// The bench's own heartbeat (the drives consume it: their watchdog) uses this node ID.
inline constexpr int kMasterNodeId = 0x7F;

inline constexpr uint32_t function_of(uint32_t cob) {
  return cob & 0x780;
}
inline constexpr int node_of(uint32_t cob) {
  return static_cast<int>(cob & 0x7F);
}

// PDO lengths of the fixed mapping.
inline constexpr uint8_t kTpdo1Len = 5, kTpdo2Len = 8, kRpdo1Len = 3, kRpdo2Len = 8, kRpdo3Len = 8;

// The fixed PDO mapping, encoded and decoded here only: the client and the simulated drives both
// use these, so the two ends cannot drift apart. Decoding checks the length (nullopt if wrong).
struct Tpdo1 {  // 0x6041 statusword, 0x6061 modes of operation display, 0x603F error code
  uint16_t statusword = 0;
  int8_t mode = 0;
  uint16_t error_code = 0;
};
struct Tpdo2 {  // 0x6064 position actual value, 0x606C velocity actual value (inc, inc/s)
  int32_t position_inc = 0, velocity_inc = 0;
};
struct Rpdo1 {  // 0x6040 controlword, 0x6060 modes of operation
  uint16_t controlword = 0;
  int8_t mode = 0;
};
struct Rpdo2 {  // 0x607A target position (inc), 0x6081 profile velocity (inc/s)
  int32_t target_inc = 0;
  uint32_t profile_velocity = 0;
};
struct Rpdo3 {  // 0x60FF target velocity (inc/s), 0x6083 profile acceleration (inc/s^2)
  int32_t target_velocity = 0;
  uint32_t profile_acceleration = 0;
};
can::Frame encode(int node, const Tpdo1& p);
can::Frame encode(int node, const Tpdo2& p);
can::Frame encode(int node, const Rpdo1& p);
can::Frame encode(int node, const Rpdo2& p);
can::Frame encode(int node, const Rpdo3& p);
std::optional<Tpdo1> decode_tpdo1(const can::Frame& f);
std::optional<Tpdo2> decode_tpdo2(const can::Frame& f);
std::optional<Rpdo1> decode_rpdo1(const can::Frame& f);
std::optional<Rpdo2> decode_rpdo2(const can::Frame& f);
std::optional<Rpdo3> decode_rpdo3(const can::Frame& f);
/// The objects a PDO carries, for messages: "0x6041 statusword, 0x6061 modes display, ...".
const char* pdo_objects(uint32_t function);

// ---- NMT ----
enum class NmtCommand : uint8_t {
  kStart = 0x01,
  kStop = 0x02,
  kPreOperational = 0x80,
  kResetNode = 0x81,
  kResetCommunication = 0x82
};
enum class NmtState : uint8_t {
  kBootUp = 0x00,
  kStopped = 0x04,
  kOperational = 0x05,
  kPreOperational = 0x7F
};
const char* nmt_state_name(uint8_t state);
/// node 0: every node.
can::Frame nmt(NmtCommand cmd, int node);
can::Frame heartbeat(int node, NmtState state);
can::Frame sync();

// ---- Object dictionary entries used ----
namespace od {
inline constexpr uint16_t kDeviceType = 0x1000;  // u32; low word 402 (0x0192) for a drive
inline constexpr uint16_t kErrorRegister = 0x1001;
inline constexpr uint16_t kConsumerHeartbeat = 0x1016;  // :01 u32 = producer node << 16 | ms
inline constexpr uint16_t kProducerHeartbeat = 0x1017;  // u16 ms
inline constexpr uint16_t kIdentity = 0x1018;           // :01 vendor, :02 product, :04 serial
inline constexpr uint16_t kErrorCode = 0x603F;          // u16, last EMCY code
inline constexpr uint16_t kControlword = 0x6040;
inline constexpr uint16_t kStatusword = 0x6041;
inline constexpr uint16_t kModesOfOperation = 0x6060;     // i8
inline constexpr uint16_t kModesDisplay = 0x6061;         // i8
inline constexpr uint16_t kPositionActual = 0x6064;       // i32 inc
inline constexpr uint16_t kVelocityActual = 0x606C;       // i32 inc/s
inline constexpr uint16_t kTargetPosition = 0x607A;       // i32 inc
inline constexpr uint16_t kSoftwareLimit = 0x607D;        // :01 min, :02 max, i32 inc
inline constexpr uint16_t kMaxProfileVelocity = 0x607F;   // u32 inc/s
inline constexpr uint16_t kProfileVelocity = 0x6081;      // u32 inc/s
inline constexpr uint16_t kProfileAcceleration = 0x6083;  // u32 inc/s^2
inline constexpr uint16_t kProfileDeceleration = 0x6084;  // u32 inc/s^2 (halt)
inline constexpr uint16_t kMaxAcceleration = 0x60C5;      // u32 inc/s^2
inline constexpr uint16_t kTargetVelocity = 0x60FF;       // i32 inc/s
// Manufacturer-specific (0x2000..0x5FFF): the sine mode and the axis kind.
inline constexpr uint16_t kSineAmplitude = 0x2000;   // i32 mdeg
inline constexpr uint16_t kSineFrequency = 0x2001;   // u32 mHz
inline constexpr uint16_t kSinePhase = 0x2002;       // i32 mdeg
inline constexpr uint16_t kContinuousAxis = 0x2010;  // u8: 1 = slip ring, no position window
}  // namespace od
/// A readable name for an object ("0x6041:00 statusword").
std::string object_name(uint16_t index, uint8_t sub);

// ---- CiA 402 ----
enum class OpMode : int8_t {
  kNone = 0,
  kProfilePosition = 1,
  kProfileVelocity = 3,
  kHoming = 6,
  kSine = -1  // manufacturer-specific (negative modes are reserved for that by CiA 402)
};
const char* mode_name(int8_t mode);

/// The one mapping between CiA 402 modes of operation and the model's words, for both ends of the
/// bus: the client picks the mode a command is sent in and reads an axis's mode from its drive's;
/// the simulated drive starts the command its mode stands for.
struct ModeMapping {
  OpMode op_mode;
  turntable::Command command;
  turntable::Mode axis_mode;
};
inline constexpr ModeMapping kModeMappings[] = {
    {OpMode::kProfilePosition, turntable::Command::kMove, turntable::Mode::kPosition},
    {OpMode::kProfileVelocity, turntable::Command::kRate, turntable::Mode::kRate},
    {OpMode::kHoming, turntable::Command::kHome, turntable::Mode::kHoming},
    {OpMode::kSine, turntable::Command::kSine, turntable::Mode::kSine}};
/// The mapping of a mode of operation as the drive holds it (0x6060), null for one none has.
const ModeMapping* mapping_of(int8_t op_mode);
/// The mode a motion command is sent in; throws std::logic_error for a command no mode starts.
OpMode op_mode_for(turntable::Command command);
/// The model's mode of an axis whose drive is in op_mode (kIdle for one no mapping has).
turntable::Mode axis_mode_of(int8_t op_mode);

namespace cw {  // controlword bits and device-control commands
inline constexpr uint16_t kSwitchOn = 1u << 0, kEnableVoltage = 1u << 1, kQuickStop = 1u << 2,
                          kEnableOperation = 1u << 3, kNewSetPoint = 1u << 4,
                          kChangeImmediately = 1u << 5, kFaultReset = 1u << 7, kHalt = 1u << 8;
inline constexpr uint16_t kShutdown = kEnableVoltage | kQuickStop;                // 0x0006
inline constexpr uint16_t kSwitchOnCmd = kShutdown | kSwitchOn;                   // 0x0007
inline constexpr uint16_t kEnableOperationCmd = kSwitchOnCmd | kEnableOperation;  // 0x000F
inline constexpr uint16_t kDisableVoltage = 0x0000;
inline constexpr uint16_t kQuickStopCmd = kEnableVoltage;  // 0x0002
inline constexpr uint16_t kDisableOperation = kSwitchOnCmd;
}  // namespace cw

namespace sw {  // statusword bits
inline constexpr uint16_t kReadyToSwitchOn = 1u << 0, kSwitchedOn = 1u << 1,
                          kOperationEnabled = 1u << 2, kFault = 1u << 3, kVoltageEnabled = 1u << 4,
                          kQuickStop = 1u << 5, kSwitchOnDisabled = 1u << 6, kWarning = 1u << 7,
                          kRemote = 1u << 9, kTargetReached = 1u << 10, kInternalLimit = 1u << 11,
                          kSetPointAck = 1u << 12,  // homing: homing attained
    kFollowingError = 1u << 13,
                          kHomed = 1u << 15;  // manufacturer-specific bit
}  // namespace sw

enum class DriveState {
  kNotReadyToSwitchOn,
  kSwitchOnDisabled,
  kReadyToSwitchOn,
  kSwitchedOn,
  kOperationEnabled,
  kQuickStopActive,
  kFaultReactionActive,
  kFault
};
/// The state the statusword shows (CiA 402 table of statusword patterns).
DriveState drive_state(uint16_t statusword);
const char* drive_state_name(DriveState s);
/// The statusword's state bits for a state (the rest is the caller's).
uint16_t state_bits(DriveState s);
/// The device-control state machine: the state a controlword leads to from `from`, or nullopt
/// when it commands no transition from there. Fault reset is edge-triggered: pass the previous
/// controlword.
std::optional<DriveState> next_state(DriveState from, uint16_t controlword, uint16_t previous);

// ---- SDO (expedited: up to 4 bytes) ----
struct SdoRequest {     // client -> server
  bool upload = false;  // read
  uint16_t index = 0;
  uint8_t sub = 0;
  uint32_t value = 0;  // download
  uint8_t size = 0;    // download: 1, 2 or 4 (0: not indicated)
};
struct SdoReply {  // server -> client
  enum class Kind { kUploaded, kDownloaded, kAbort } kind = Kind::kAbort;
  uint16_t index = 0;
  uint8_t sub = 0;
  uint32_t value = 0;  // uploaded value, or abort code
  uint8_t size = 0;
};
can::Frame sdo_upload(int node, uint16_t index, uint8_t sub);
can::Frame sdo_download(int node, uint16_t index, uint8_t sub, uint32_t value, uint8_t size);
can::Frame sdo_upload_reply(int node, uint16_t index, uint8_t sub, uint32_t value, uint8_t size);
can::Frame sdo_download_reply(int node, uint16_t index, uint8_t sub);
can::Frame sdo_abort(int node, uint16_t index, uint8_t sub, uint32_t code, bool from_server = true);
/// Parses a client request (0x600 + node); nullopt if it is no expedited request (segmented
/// transfers and malformed frames: the server answers those with an abort).
std::optional<SdoRequest> parse_sdo_request(const can::Frame& f);
std::optional<SdoReply> parse_sdo_reply(const can::Frame& f);
/// The CiA 301 text of an SDO abort code.
const char* sdo_abort_name(uint32_t code);
namespace abort_code {
inline constexpr uint32_t kCommandInvalid = 0x05040001, kTimeout = 0x05040000,
                          kWriteOnly = 0x06010001, kReadOnly = 0x06010002, kNoObject = 0x06020000,
                          kLengthMismatch = 0x06070010, kNoSubindex = 0x06090011,
                          kValueRange = 0x06090030, kValueTooHigh = 0x06090031,
                          kValueTooLow = 0x06090032, kGeneral = 0x08000000,
                          kDeviceState = 0x08000022;
}

// ---- EMCY ----
struct Emcy {
  uint16_t code = 0;
  uint8_t error_register = 0;
};
can::Frame emcy(int node, const Emcy& e);
std::optional<Emcy> parse_emcy(const can::Frame& f);
const char* emcy_name(uint16_t code);
/// The EMCY code a drive sends for a latched axis fault, and back.
uint16_t emcy_for_fault(turntable::Fault f);
turntable::Fault fault_for_emcy(uint16_t code);

// ---- Units: 1 increment = 1 mdeg (and 1 mHz for a sine's frequency); times in ms ----
inline constexpr double kIncPerDeg = 1000.0;
/// Degrees (deg/s, deg/s^2, Hz) of a value in increments (inc/s, inc/s^2, mHz).
constexpr double from_inc(double inc) {
  return inc / kIncPerDeg;
}
/// Seconds of a time in ms (heartbeat producer and consumer times, the watchdog).
constexpr double s_from_ms(double ms) {
  return ms / 1000.0;
}
inline int32_t to_inc(double deg) {
  return static_cast<int32_t>(std::lround(deg * kIncPerDeg));
}
inline uint32_t to_uinc(double deg) {  // magnitudes: profile velocity, acceleration, frequency
  return static_cast<uint32_t>(std::lround(std::abs(deg) * kIncPerDeg));
}
/// "0x1A2B" with `digits` hex digits, for messages.
std::string hex(uint32_t v, int digits);

// ---- Little-endian helpers (CANopen is little-endian) ----
inline void put_u16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
inline void put_u32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline uint16_t get_u16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (p[1] << 8));
}
inline uint32_t get_u32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}

}  // namespace hilbench::turntable::canopen
