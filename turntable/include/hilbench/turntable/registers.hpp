#pragma once
// The hilbench turntable Modbus register map, version 1: the one definition that both the client
// and the simulated controller include. turntable/REGISTERS.md documents it for third parties; keep
// the two in step.
//
// Conventions: register addresses are 0-based protocol addresses. 32-bit values take two
// consecutive registers, HIGH word first (big-endian word order, as Modbus itself is big-endian per
// register). Angles are signed millidegrees (mdeg), rates mdeg/s, accelerations mdeg/s^2,
// frequencies mHz.
#include <cstdint>

namespace hilbench::turntable::regs {

inline constexpr int kAxes = 3;  // 0 = inner/roll, 1 = middle/pitch, 2 = outer/yaw
inline constexpr uint16_t kMapVersion = 1;
inline constexpr uint16_t kMagic = 0x4842;  // "HB"

// ---- Input registers (function 04, read-only) ----
inline constexpr uint16_t kInMagic = 0x0000;
inline constexpr uint16_t kInVersion = 0x0001;
inline constexpr uint16_t kInControllerTimeMs = 0x0002;  // uint32, controller uptime in ms
inline constexpr uint16_t kInGlobalStatus = 0x0004;      // GlobalStatus bits
inline constexpr uint16_t kInHeaderCount = 5;

inline constexpr uint16_t kInAxisBase = 0x0100;  // axis a starts at kInAxisBase + a * kInAxisStride
inline constexpr uint16_t kInAxisStride = 0x0010;
enum AxisInput : uint16_t {
  kInStatus = 0,     // AxisStatus bits
  kInFault = 1,      // FaultCode of the latched fault, 0 when none
  kInMode = 2,       // AxisMode
  kInPosition = 4,   // int32 mdeg, encoder position (quantised to 1 mdeg)
  kInRate = 6,       // int32 mdeg/s
  kInTarget = 8,     // int32 mdeg, the active position target (moves) or sine offset
  kInAxisUsed = 10,  // registers of the stride in use
};
/// One full poll is a single read from kInPollBase: controller time and global status (copies of
/// 0x0002..0x0004), one reserved register, then every axis's status block.
inline constexpr uint16_t kInPollBase = 0x00FC;
inline constexpr uint16_t kInPollTimeMs = 0x00FC;  // uint32, same as kInControllerTimeMs
inline constexpr uint16_t kInPollGlobal = 0x00FE;  // same as kInGlobalStatus
inline constexpr uint16_t kInPollCount =
    (kInAxisBase - kInPollBase) + kInAxisStride * (kAxes - 1) + kInAxisUsed;  // 46

inline constexpr uint16_t kInLimitBase = 0x0180;  // axis a at kInLimitBase + a * kInLimitStride
inline constexpr uint16_t kInLimitStride = 0x0010;
enum AxisLimitInput : uint16_t {
  kLimMinPos = 0,      // int32 mdeg
  kLimMaxPos = 2,      // int32 mdeg
  kLimMaxRate = 4,     // int32 mdeg/s
  kLimMaxAccel = 6,    // int32 mdeg/s^2
  kLimContinuous = 8,  // 1: slip-ring axis, position window not enforced
  kLimUsed = 9,
};

// ---- Holding registers (functions 03, 06, 16) ----
inline constexpr uint16_t kHoldHeartbeat = 0x0000;          // client writes any changing value
inline constexpr uint16_t kHoldWatchdogTimeoutMs = 0x0001;  // 0 disables the watchdog
inline constexpr uint16_t kHoldRemote = 0x0002;  // 1 remote (bus commands obeyed), 0 local

inline constexpr uint16_t kHoldAxisBase = 0x0200;  // axis a at kHoldAxisBase + a * kHoldAxisStride
inline constexpr uint16_t kHoldAxisStride = 0x0010;
enum AxisHolding : uint16_t {
  kCmdTarget = 0,     // int32 mdeg: move target, or sine offset
  kCmdRate = 2,       // int32 mdeg/s: move's peak rate, or rate mode's rate
  kCmdAccel = 4,      // int32 mdeg/s^2: acceleration for move, rate and stop
  kCmdAmplitude = 6,  // int32 mdeg: sine amplitude
  kCmdFrequency = 8,  // int32 mHz: sine frequency
  kCmdPhase = 10,     // int32 mdeg: sine phase
  kCmdCommand = 15,   // Command: write last; the parameters above are read when it is written
  kCmdCount = 16,
};

enum class Command : uint16_t {
  kNone = 0,
  kMove = 1,
  kRate = 2,
  kSine = 3,
  kStop = 4,           // controlled stop at the commanded (or maximum) deceleration
  kEmergencyStop = 5,  // stop at maximum deceleration, latches fault kEmergencyStop
  kHome = 6,           // move to 0 at half the maximum rate, sets the homed bit
  kEnable = 7,
  kDisable = 8,
  kFaultReset = 9,
};

enum class AxisMode : uint16_t {
  kIdle = 0,
  kPosition = 1,
  kRate = 2,
  kSine = 3,
  kHoming = 4,
  kStopping = 5
};

enum AxisStatus : uint16_t {
  kStEnabled = 1u << 0,
  kStMoving = 1u << 1,
  kStInPosition = 1u << 2,
  kStFault = 1u << 3,
  kStHomed = 1u << 4,
};

enum GlobalStatus : uint16_t {
  kGsRemote = 1u << 0,
  kGsWatchdogTripped = 1u << 1,
  kGsEmergencyStop = 1u << 2,
};

enum class FaultCode : uint16_t {
  kNone = 0,
  kPositionLimit = 1,
  kRateLimit = 2,
  kAccelLimit = 3,
  kWatchdog = 4,
  kEmergencyStop = 5,
  kFollowingError = 6,  // the axis did not follow its command (stuck)
  kNotEnabled = 7,
  kDriveError = 8,  // a drive reported an error of its own (CAN: the EMCY code says which)
};

const char* fault_name(FaultCode code);
const char* mode_name(AxisMode mode);

// 32-bit values over two registers, high word first.
inline void put_i32(uint16_t* regs, int32_t v) {
  const auto u = static_cast<uint32_t>(v);
  regs[0] = static_cast<uint16_t>(u >> 16);
  regs[1] = static_cast<uint16_t>(u & 0xFFFFu);
}
inline int32_t get_i32(const uint16_t* regs) {
  return static_cast<int32_t>((static_cast<uint32_t>(regs[0]) << 16) | regs[1]);
}

}  // namespace hilbench::turntable::regs
