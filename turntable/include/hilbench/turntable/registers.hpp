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
#include <optional>

#include "hilbench/turntable/model.hpp"

namespace hilbench::turntable::regs {

using turntable::kAxes;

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
/// The watchdog timeout in ms as holding register kHoldWatchdogTimeoutMs has it: a client that
/// armed it sees on every poll whether anyone changed it.
inline constexpr uint16_t kInPollWatchdogMs = 0x00FF;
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
// Ownership (REGISTERS.md): the connection that writes remote = 1 owns the controller until it
// writes remote = 0, closes, or the watchdog trips. Meanwhile any other connection may only read,
// and write a stop or an emergency stop; every other write is answered with exception 06.
inline constexpr uint16_t kExceptionBusy = 0x06;  // Modbus "server device busy"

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

// The model's words as register values (model.hpp); the client and the simulated controller both
// go through these, and nothing else knows the numbers.
enum AxisStatus : uint16_t {  // kInStatus bits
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
  kGsOwned = 1u << 3,  // a connection owns the controller
};

// kCmdCommand: 0 none, 1 move, 2 rate, 3 sine, 4 stop, 5 emergency stop, 6 home, 7 enable,
// 8 disable, 9 fault reset. kInMode: 0 idle, 1 position, 2 rate, 3 sine, 4 homing, 5 stopping.
// kInFault: 0 none, 1 position limit, 2 rate limit, 3 acceleration limit, 4 watchdog,
// 5 emergency stop, 6 following error, 7 not enabled, 8 drive error.
uint16_t encode(Command c);
uint16_t encode(Mode m);
uint16_t encode(Fault f);
uint16_t encode(const AxisFlags& f);
/// nullopt: a value the map does not define.
std::optional<Command> decode_command(uint16_t v);
Mode decode_mode(uint16_t v);    // unknown: kIdle
Fault decode_fault(uint16_t v);  // unknown: kDriveError
AxisFlags decode_flags(uint16_t bits);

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
