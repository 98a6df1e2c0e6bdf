#pragma once
// The turntable model's vocabulary: what an axis is told (Command), what it is doing (Mode), what
// went wrong (Fault) and its state flags. Every transport only encodes and decodes these: Modbus
// as the register values of registers.hpp, CANopen as CiA 402 controlwords, statuswords, modes of
// operation and EMCY codes (canopen.hpp).
#include <array>

namespace hilbench::turntable {

inline constexpr int kAxes = 3;  // 0 = inner/roll, 1 = middle/pitch, 2 = outer/yaw
inline constexpr std::array<const char*, kAxes> kAxisNames = {"roll", "pitch", "yaw"};

enum class Command {
  kNone,
  kMove,
  kRate,
  kSine,
  kStop,           // controlled stop at the commanded (or maximum) deceleration
  kEmergencyStop,  // stop at maximum deceleration, latches Fault::kEmergencyStop
  kHome,           // move to 0 at half the maximum rate, sets the homed flag
  kEnable,
  kDisable,
  kFaultReset,
};

enum class Mode { kIdle, kPosition, kRate, kSine, kHoming, kStopping };

enum class Fault {
  kNone,
  kPositionLimit,
  kRateLimit,
  kAccelLimit,
  kWatchdog,
  kEmergencyStop,
  kFollowingError,  // the axis did not follow its command (stuck)
  kNotEnabled,
  kDriveError,  // a drive reported an error of its own (CAN: the EMCY code says which)
};

/// An axis's state as every controller reports it.
struct AxisFlags {
  bool enabled = false;
  bool moving = false;
  bool in_position = false;
  bool fault = false;  // a latched fault (Fault says which)
  bool homed = false;
  bool operator==(const AxisFlags&) const = default;
};

/// The controller's state as a whole.
struct TableFlags {
  bool remote = false;            // bus commands obeyed (else local control)
  bool watchdog_tripped = false;  // the bench fell silent: the axes were stopped
  bool emergency_stop = false;
  bool owned = false;  // a client holds control of the controller
  /// The controller's watchdog timeout as it stands (0: off); -1 when the wire does not report it.
  double watchdog_timeout_s = -1;
};

const char* command_name(Command c);
const char* mode_name(Mode m);
const char* fault_name(Fault f);

}  // namespace hilbench::turntable
