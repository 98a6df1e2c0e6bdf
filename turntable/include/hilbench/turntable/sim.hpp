#pragma once
// The simulated 3-axis table and the libmodbus TCP server that exposes it with the register map of
// registers.hpp. The table is also the truth source of the simulated world: the simulated sensors
// ask it for the attitude at their sample times, so every device sees the same motion.
#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/turntable/axis.hpp"
#include "hilbench/turntable/uri.hpp"

typedef struct _modbus modbus_t;

namespace hilbench::turntable {

/// Table limits of the default simulated table (also fixtures/sim/default.yaml's defaults).
TableLimits default_table_limits();

class SimulatedTable {
 public:
  SimulatedTable(const TableLimits& limits, core::Clock& clock);

  /// Attitude (roll, pitch, yaw) in degrees at simulated time t_s; time only moves forward.
  std::array<double, kAxes> attitude_deg(double t_s);
  core::Clock& clock() const { return clock_; }
  const TableLimits& limits() const { return limits_; }

  // Everything below is used by the server with the lock held via the Access guard.
  struct Access {
    explicit Access(SimulatedTable& t) : lock(t.mutex_), table(t) {
      t.advance_locked(t.clock_.now_s());
    }
    std::unique_lock<std::mutex> lock;
    SimulatedTable& table;
    AxisDynamics& axis(int a) { return table.axes_[a]; }
  };

 private:
  void advance_locked(double t_s);

  TableLimits limits_;
  core::Clock& clock_;
  std::mutex mutex_;
  std::array<AxisDynamics, kAxes> axes_;
};

/// Fault injection for tests: what the simulated controller does wrong, on purpose.
struct ServerFaults {
  std::atomic<bool> silent{false};     // stop answering (requests are read and dropped)
  std::atomic<int> exception_code{0};  // answer every request with this Modbus exception
  std::atomic<int> stuck_axis{-1};     // this axis ignores motion commands (-> following error)
  std::atomic<int> fault_axis{-1};     // latch fault_code on this axis once (then back to -1)
  std::atomic<int> fault_code{static_cast<int>(Fault::kFollowingError)};
};

/// Modbus server of the simulated table: TCP on host:port (port 0: a free one, see port()), or RTU
/// on a serial device (the unit ID, baud and parity of the URI).
class ModbusTableServer {
 public:
  ModbusTableServer(SimulatedTable& table, std::string host = "127.0.0.1", int port = 0);
  ModbusTableServer(SimulatedTable& table, const TurntableUri& listen);
  ~ModbusTableServer();
  ModbusTableServer(const ModbusTableServer&) = delete;
  ModbusTableServer& operator=(const ModbusTableServer&) = delete;

  /// Binds (or opens the serial device) and starts serving; returns once it listens.
  void start();
  void stop();
  int port() const { return listen_.port; }
  std::string uri() const;
  ServerFaults& faults() { return faults_; }
  /// Requests answered so far (for tests and the progress display).
  uint64_t requests() const { return requests_.load(); }
  /// The controller's reply to one Modbus TCP request frame (MBAP header and PDU) as a client
  /// would read it, without start() or a connection: for tests and the request fuzzer. What is no
  /// frame gets no reply.
  std::vector<uint8_t> answer(const std::vector<uint8_t>& frame);

 private:
  struct Controller;
  void serve_tcp();
  void serve_frame(modbus_t* ctx, const uint8_t* frame, long bytes, int conn);
  void serve_rtu();

  SimulatedTable& table_;
  TurntableUri listen_;
  std::unique_ptr<Controller> controller_;
  modbus_t* rtu_ = nullptr;
  int listen_fd_ = -1;
  std::atomic<bool> running_{false};
  std::atomic<uint64_t> requests_{0};
  core::Thread thread_;
  ServerFaults faults_;
};

}  // namespace hilbench::turntable
