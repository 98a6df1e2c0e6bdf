#pragma once
// Simulated CiA 402 drives, one per axis of a SimulatedTable, on a SocketCAN interface: the same
// axis dynamics and limits as the Modbus controller (AxisDynamics), behind CANopen NMT, SDO, the
// fixed PDO mapping of canopen.hpp, heartbeat producer and consumer, and EMCY.
#include <array>
#include <atomic>
#include <memory>
#include <string>
#include <thread>

#include "hilbench/turntable/can.hpp"
#include "hilbench/turntable/sim.hpp"

namespace hilbench::turntable {

/// What the simulated drives do wrong, on purpose (tests). Node IDs, -1/0 for none.
struct CanFaults {
  std::atomic<int> silent_node{-1};          // this node stops sending anything (connector pulled)
  std::atomic<int> sdo_abort_node{-1};       // this node aborts every SDO access to ...
  std::atomic<uint16_t> sdo_abort_index{0};  // ... this object
  std::atomic<uint32_t> sdo_abort_code{0x08000022};
  std::atomic<int> short_tpdo_node{-1};  // this node sends TPDO2 with 6 bytes instead of 8
  std::atomic<int> stuck_axis{-1};       // this axis ignores motion (-> following error, EMCY)
  std::atomic<int> fault_axis{-1};       // latch fault_code on this axis once (-> EMCY)
  std::atomic<int> fault_code{static_cast<int>(turntable::Fault::kFollowingError)};
  std::atomic<bool> bus_off{false};  // put one bus-off error frame on the bus
};

class CanTableServer {
 public:
  /// node_ids[a] serves axis a.
  CanTableServer(SimulatedTable& table, std::string ifname,
                 std::array<int, kAxes> node_ids = {1, 2, 3});
  ~CanTableServer();
  CanTableServer(const CanTableServer&) = delete;
  CanTableServer& operator=(const CanTableServer&) = delete;

  /// Opens the interface, sends the boot-up heartbeats and starts serving.
  void start();
  void stop();
  std::string uri() const;
  CanFaults& faults() { return faults_; }
  uint64_t frames_received() const { return frames_rx_.load(); }
  uint64_t frames_sent() const { return frames_tx_.load(); }

 private:
  class Drive;
  void serve();
  void tick(SimulatedTable::Access& acc, double now);
  double next_event_s() const;
  void dispatch(const can::Frame& f, SimulatedTable::Access& acc, double now);

  SimulatedTable& table_;
  std::string ifname_;
  std::array<int, kAxes> node_ids_;
  std::unique_ptr<can::Socket> socket_;
  std::array<std::unique_ptr<Drive>, kAxes> nodes_;
  std::atomic<bool> running_{false};
  std::atomic<uint64_t> frames_rx_{0}, frames_tx_{0};
  core::Thread thread_;
  CanFaults faults_;
};

}  // namespace hilbench::turntable
