#pragma once
// The sensor seams: what the run engine knows of a magnetometer and of a GNSS receiver, whatever
// the model (as turntable::TurntableClient is for the table). A new model is its driver and its
// simulator, one entry in the model table of devices.cpp, and its tests (docs/adding-a-sensor.md).
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/sensors/bn250.hpp"
#include "hilbench/sensors/capture.hpp"
#include "hilbench/sensors/gnss.hpp"

namespace hilbench::sensors {

/// A magnetometer sample in physical units: the field in gauss in the sensor's frame, and when the
/// host received it (clock time; the time on the device's sample grid is fitted after the run).
struct MagSample {
  double t_rx_s = 0;
  std::array<double, 3> field_gauss{};
};

/// How a profile wants a magnetometer's stream: the model, its output format (the model's own
/// word, e.g. "binary") and the sample rate.
struct MagSettings {
  std::string model = "hmr2300r";
  std::string format = "binary";
  int rate_hz = 154;
};

/// Where a unit is: its own serial port, or a shared RS-485 bus and its device ID (-1: none).
struct MagPort {
  std::string device;
  int baud = 19200;
  int device_id = -1;
};

/// What a stream decoder saw: bytes read, samples decoded, bytes that were no sample.
struct StreamStats {
  uint64_t bytes = 0, samples = 0, dropped_bytes = 0, resyncs = 0, lines_skipped = 0;
  uint64_t bad_checksum = 0;
};

/// Every byte read from a port, with its receipt time (the raw capture).
using RawSink = std::function<void(const uint8_t* data, size_t n, double t_s)>;

class Magnetometer {
 public:
  virtual ~Magnetometer() = default;
  /// Finds the unit on its port and returns its serial number as the device reports it; throws
  /// naming the port and what did not answer.
  virtual std::string identify() = 0;
  /// Sets the stream as asked, each step checked against the device's replies.
  virtual void configure(const MagSettings& settings) = 0;
  virtual void start() = 0;
  /// Stops the stream; never throws (teardown).
  virtual void stop() noexcept = 0;
  /// Gives the unit back with the settings it stores (what it powers up with) when this run
  /// changed any, so the next run or tool finds it as this one did; never throws (teardown).
  virtual void release() noexcept = 0;
  /// Reads what arrives until deadline_s at the latest (one read) and appends the samples; throws
  /// when the port has gone.
  virtual void poll_until(double deadline_s, std::vector<MagSample>& out) = 0;
  /// A descriptor that is readable when poll_until has something to read: one thread can wait on
  /// many units (core::Clock::wait_fds).
  virtual int wait_fd() const = 0;
  /// The run has given this unit up and reads it no more: what it still sends must not hold a
  /// lockstep clock's time (core::SerialPort::stop_listening). From the thread that polls.
  virtual void stop_listening() noexcept = 0;
  /// Receipt time of the last sample (or of start()).
  virtual double last_sample_s() const = 0;
  virtual StreamStats stats() const = 0;
  /// Stream offset (bytes received) at which the sample stream started.
  virtual uint64_t stream_start_offset() const = 0;
  /// "HMR2300R on /dev/pts/3".
  virtual std::string describe() const = 0;
};

/// Several units of one model on one RS-485 line, each answering to its device ID. Continuous
/// output from several would collide on the shared pair, so they are read by polling each in
/// turn: one sample per unit per round.
class MagnetometerBus {
 public:
  virtual ~MagnetometerBus() = default;
  /// Each unit's serial number, in the order of the IDs; throws naming an ID that is silent.
  virtual std::vector<std::string> identify() = 0;
  /// The output format on each unit; rate_hz: how often each will be polled.
  virtual void configure(const MagSettings& settings, double rate_hz) = 0;
  virtual void start() = 0;
  /// Polls unit i once, waiting for its reply until deadline_s; appends what decoded.
  virtual void poll(size_t unit, double deadline_s, std::vector<MagSample>& out) = 0;
  /// Seconds of line time one poll takes: the request and the reply at the line's baud rate.
  virtual double poll_time_s() const = 0;
  virtual StreamStats stats(size_t unit) const = 0;
  virtual uint64_t stream_start_offset(size_t unit) const = 0;
  /// Each unit back with its stored settings (Magnetometer::release); never throws.
  virtual void release() noexcept = 0;
  virtual std::string describe() const = 0;  // "RS-485 line /dev/pts/4 (4 HMR2300R)"
};

/// A model's simulator on a pty, as the simulated world drives it.
class SimulatedMagnetometer {
 public:
  virtual ~SimulatedMagnetometer() = default;
  virtual void start() = 0;
  virtual void stop() = 0;
  /// The pty's device path: what the driver opens as its serial port.
  virtual std::string device_path() const = 0;
  virtual uint64_t samples_sent() const = 0;
  /// Stops answering and sending (a dead device), or comes back.
  virtual void inject_dead(bool dead) = 0;
};

/// What a simulated unit is and how it powers up; its field comes from the simulated world.
struct MagSimConfig {
  std::string serial_number;
  int device_id = 0;  // the ID it answers to (a shared line's units have each their own)
  std::string format = "ascii";
  int rate_hz = 20;
  int baud = 19200;
  /// The field at the sensor (sensor frame, gauss) at simulated time t_s.
  std::function<std::array<double, 3>(double t_s)> field_gauss;
  /// A noisy line: this fraction of the frames it sends arrive garbled (seeded).
  double frame_error_rate = 0;
  uint64_t seed = 1;
};

struct MagnetometerModel {
  std::string name;     // the word in profiles and station files: "hmr2300r"
  std::string display;  // "HMR2300R"
  /// What the model cannot do of these settings, in words ("" when it can).
  std::function<std::string(const MagSettings&)> check;
  std::function<std::unique_ptr<Magnetometer>(const MagPort&, core::Clock&, RawSink)> open;
  /// The samples a raw capture holds from from_offset on, stamped by the live driver's rule.
  std::function<std::vector<MagSample>(
      const std::string& bytes, const std::vector<CaptureChunk>& chunks, uint64_t from_offset,
      const MagSettings& settings, StreamStats* stats)>
      replay;
  /// Its simulator, serving a pty as the device would.
  std::function<std::unique_ptr<SimulatedMagnetometer>(core::Clock&, const MagSimConfig&)> simulate;
  /// Several units on one shared line (null: the model has no multi-drop line). raw[i]: unit i's
  /// capture (the replies it sent).
  std::function<std::unique_ptr<MagnetometerBus>(const std::string& device, int baud,
                                                 const std::vector<int>& device_ids, core::Clock&,
                                                 std::vector<RawSink> raw)>
      open_bus;
  /// Seconds of line time one poll of one unit on a shared line takes at `baud` (null: the model
  /// has no multi-drop line): what bounds the rate several units on one line can be read at.
  std::function<double(const MagSettings&, int baud)> poll_time_s;
  /// Its simulator as units on a shared line: each config's device_id, the line's pty and baud.
  std::function<std::unique_ptr<SimulatedMagnetometer>(core::Clock&, const MagSimConfig&,
                                                       core::SharedLine& line)>
      simulate_on_line;
};

/// The model of that name; throws std::invalid_argument listing the known ones.
const MagnetometerModel& magnetometer_model(const std::string& name);
bool is_magnetometer_model(const std::string& name);
/// "hmr2300r, bn250": every model's name, for messages.
std::string sensor_model_names();

/// How a profile wants the receiver: navigation rate, line speed (0: the model's choice for the
/// rate) and output ("nmea" or "ubx").
struct GnssSettings {
  std::string model = "bn250";
  int rate_hz = 1;
  int baud = 0;
  std::string output = "nmea";
};

class Gnss {
 public:
  virtual ~Gnss() = default;
  /// Finds the receiver at whatever rate it talks (the last run may have left it anywhere), then
  /// sets line speed, output and rate, each acknowledged; fixes that arrive meanwhile go to
  /// `during`.
  virtual void configure(const GnssSettings& settings, std::vector<GnssFix>& during) = 0;
  /// What the receiver says it is (its firmware), "" when it does not say.
  virtual std::string identity() const = 0;
  /// Gives the receiver back with the configuration it saved (its power-up one) when this run
  /// changed it; never throws (teardown).
  virtual void release() noexcept = 0;
  virtual void poll_until(double deadline_s, std::vector<GnssFix>& out) = 0;
  /// Ends the epoch being assembled (the run's end), as replay does at the end of a capture.
  virtual void flush(std::vector<GnssFix>& out) = 0;
  /// A descriptor that is readable when poll_until has something to read.
  virtual int wait_fd() const = 0;
  /// As Magnetometer::stop_listening.
  virtual void stop_listening() noexcept = 0;
  virtual int baud() const = 0;
  virtual StreamStats stats() const = 0;
  virtual std::string describe() const = 0;
};

struct GnssModel {
  std::string name;     // "bn250"
  std::string display;  // "BN-250"
  std::function<std::unique_ptr<Gnss>(const std::string& device, int baud, core::Clock&, RawSink)>
      open;
  std::function<std::vector<GnssFix>(const std::string& bytes,
                                     const std::vector<CaptureChunk>& chunks, StreamStats* stats)>
      replay;
  /// Its simulator at `site` (1 Hz at power-up, its noise from `seed`), serving a pty.
  std::function<std::unique_ptr<SimulatedGnss>(core::Clock&, const GnssSite& site, uint64_t seed)>
      simulate;
};

const GnssModel& gnss_model(const std::string& name);
bool is_gnss_model(const std::string& name);

}  // namespace hilbench::sensors
