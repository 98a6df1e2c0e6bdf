// The words every module shares: one error base, one set of outcomes.
#include <gtest/gtest.h>

#include <string>
#include <type_traits>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/app/lock.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/core/serial.hpp"
#include "hilbench/records/database.hpp"
#include "hilbench/sensors/bn250.hpp"
#include "hilbench/sensors/hmr2300r.hpp"
#include "hilbench/turntable/can.hpp"
#include "hilbench/turntable/client.hpp"

namespace {
template <class E>
constexpr bool is_hilbench_error = std::is_base_of_v<hilbench::Error, E>;
}  // namespace

// A catch of hilbench::Error takes what any module raises for a device, a link, a limit, a file or
// a profile (and, being a runtime_error, so does every older catch).
TEST(Vocabulary, EveryModulesErrorIsAHilbenchError) {
  static_assert(is_hilbench_error<hilbench::core::SerialError>);
  static_assert(is_hilbench_error<hilbench::app::BusyError>);
  static_assert(is_hilbench_error<hilbench::bench::ProfileError>);
  static_assert(is_hilbench_error<hilbench::analysis::CalibrationError>);
  static_assert(is_hilbench_error<hilbench::sensors::hmr2300r::DeviceError>);
  static_assert(is_hilbench_error<hilbench::sensors::bn250::DeviceError>);
  static_assert(is_hilbench_error<hilbench::turntable::TurntableError>);
  static_assert(is_hilbench_error<hilbench::turntable::LimitError>);
  static_assert(is_hilbench_error<hilbench::turntable::can::CanError>);
  static_assert(is_hilbench_error<hilbench::records::Unreachable>);
  static_assert(std::is_base_of_v<std::runtime_error, hilbench::Error>);
  // A file that is not there: an Error naming the file and the system's word for it.
  try {
    (void)hilbench::core::read_file("/nonexistent/hilbench-vocabulary");
    ADD_FAILURE() << "read a file that does not exist";
  } catch (const hilbench::Error& e) {
    EXPECT_EQ(std::string(e.what()),
              "/nonexistent/hilbench-vocabulary: cannot open (No such file or directory)");
  }
}
