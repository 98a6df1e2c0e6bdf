#pragma once
// The simulated world: one model from which every simulated device speaks its real wire protocol.
// Turntable axis angles -> body attitude -> WMM field at the site rotated into the body -> soft
// iron, hard iron, noise and jump points -> HMR2300R counts on a pty. The GNSS receiver reports the
// same site on another pty; the table is served over Modbus TCP on 127.0.0.1.
#include <Eigen/Dense>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "hilbench/analysis/field.hpp"
#include "hilbench/core/clock.hpp"
#include "hilbench/sensors/devices.hpp"
#include "hilbench/sensors/gnss.hpp"
#include "hilbench/turntable/cia402_sim.hpp"
#include "hilbench/turntable/sim.hpp"

namespace hilbench::bench {

/// One simulated magnetometer: what it does wrong (what the calibration must remove) and how it
/// powers up.
struct MagUnitConfig {
  std::string model = "hmr2300r";  // which model's simulator (sensors/devices.hpp)
  std::string serial_number = "2300R-00417";
  Eigen::Vector3d hard_iron_gauss{0.12, -0.08, 0.05};
  Eigen::Matrix3d soft_iron = Eigen::Matrix3d::Identity();
  Eigen::Vector3d misalignment_deg{0, 0, 0};  // sensor frame relative to the table's inner axis
  double noise_gauss = 0.004;
  double jump_rate = 0.01;       // fraction of samples thrown off
  double jump_gauss = 0.12;      // by this much (random direction)
  double frame_error_rate = 0;   // fraction of frames a noisy line garbles (a sample lost)
  std::string format = "ascii";  // power-up output, as from the factory (the driver sets the
  int rate_hz = 20;              // profile's): ASCII, 20 samples/s, 9600 baud (datasheet)
  int baud = 9600;
  std::string bus;    // a shared RS-485 line's name ("": a port of its own)
  int device_id = 0;  // the ID it answers to (on a bus, each unit its own)
  int line = 0;       // where it was written
};

struct SimConfig {
  /// The simulated magnetometers: the `units:` list, or the `magnetometer:` section as one unit.
  std::vector<MagUnitConfig> units{MagUnitConfig{}};
  sensors::GnssSite site;
  /// The simulated receiver's model (the sensors' model table; the profiles' default).
  std::string gnss_model = sensors::GnssSettings{}.model;
  turntable::TableLimits table = turntable::default_table_limits();
  std::string file;  // where it came from, for the manifest
};

/// Reads a sim config YAML (keys in fixtures/sim/default.yaml); errors are "file:line: message".
SimConfig load_sim_config(const std::string& path);

/// A table config: the limits of a real table, as the `turntable:` section of a sim config YAML.
turntable::TableLimits load_table_config(const std::string& path);

class SimWorld {
 public:
  /// table_listen: where the simulated table serves: empty for Modbus TCP on 127.0.0.1 (a free
  /// port), or can://INTERFACE?nodes=... for simulated CiA 402 drives on that SocketCAN bus.
  SimWorld(const SimConfig& cfg, core::Clock& clock, const analysis::ReferenceField& field,
           uint64_t seed, const std::string& table_listen = "");
  ~SimWorld();
  void start();
  void stop();

  std::string turntable_uri() const { return can_ ? can_->uri() : server_->uri(); }
  size_t magnetometers() const { return mags_.size(); }
  /// The pty of magnetometer i (the order of the config's units): its own, or its bus's.
  std::string magnetometer_path(size_t i = 0) const { return mags_.at(i)->device_path(); }
  /// The device ID unit i answers to on its bus; -1 for a unit on a port of its own.
  int magnetometer_bus_id(size_t i) const {
    return cfg_.units.at(i).bus.empty() ? -1 : cfg_.units.at(i).device_id;
  }
  std::string gnss_path() const { return gnss_->device_path(); }
  turntable::ModbusTableServer& server() { return *server_; }
  /// The CiA 402 drives (null unless the table serves on CAN).
  turntable::CanTableServer* can_server() { return can_.get(); }
  turntable::SimulatedTable& table() { return *table_; }
  /// The clock every simulated device runs on (tests schedule faults at its instants).
  core::Clock& clock() { return clock_; }
  sensors::SimulatedMagnetometer& magnetometer(size_t i = 0) { return *mags_.at(i); }
  sensors::SimulatedGnss& gnss() { return *gnss_; }
  /// The site's field (NED, gauss) the simulated magnetometers see.
  const Eigen::Vector3d& field_ned_gauss() const { return h_n_gauss_; }

 private:
  struct Unit {
    MagUnitConfig cfg;
    Eigen::Matrix3d mis;
    std::mt19937_64 rng;  // its own noise: one unit's samples never shift another's
  };
  std::array<double, 3> sensor_field(Unit& u, double t_s);

  SimConfig cfg_;
  core::Clock& clock_;
  Eigen::Vector3d h_n_gauss_;
  std::vector<std::unique_ptr<Unit>> units_;
  std::unique_ptr<turntable::SimulatedTable> table_;
  std::unique_ptr<turntable::ModbusTableServer> server_;
  std::unique_ptr<turntable::CanTableServer> can_;
  std::map<std::string, std::unique_ptr<core::SharedLine>> lines_;  // by bus name
  std::vector<std::unique_ptr<sensors::SimulatedMagnetometer>> mags_;
  std::unique_ptr<sensors::SimulatedGnss> gnss_;
};

}  // namespace hilbench::bench
