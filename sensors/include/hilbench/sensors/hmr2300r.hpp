#pragma once
// Honeywell HMR2300R: the wire format (one definition, used by the driver, the simulator and
// replay), the stream decoder, the driver and the simulator. Facts from the datasheet, see
// docs/protocols.md.
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/serial.hpp"

namespace hilbench::sensors::hmr2300r {

inline constexpr double kCountsPerGauss = 15000.0;  // datasheet: 15,000 counts = 1 gauss
inline constexpr int kMaxCounts = 30000;            // +/-2 gauss range
inline constexpr size_t kBinaryFrameBytes = 7;      // XH XL YH YL ZH ZL CR
inline constexpr size_t kAsciiFrameBytes = 28;      // "-02,456  +01,234  -00,234  " CR
inline constexpr uint8_t kCR = 0x0D;
inline constexpr uint8_t kEsc = 0x1B;
inline constexpr std::array<int, 10> kRatesHz = {10, 20, 25, 30, 40, 50, 60, 100, 123, 154};

/// The command set and its replies, one definition for the driver and the simulator, read off the
/// HMR2300 datasheet's command table (Honeywell, "Smart Digital Magnetometer HMR2300", table
/// "HMR2300 Commands"; its footnote: "¬" is a carriage return, "_" a space, hex 20). A command goes
/// out as "*dd" + command + CR, dd the unit's device ID (99: every unit on the line); each reply is
/// its text + CR, about 2 ms after the command's CR. docs/protocols.md lists where the datasheet
/// is silent and which behaviour was chosen.
namespace cmd {
inline constexpr const char kWriteEnable[] = "WE", kQueryId[] = "ID=", kSetIdPrefix[] = "ID=";
inline constexpr const char kBaud19200[] = "!BR=F", kBaud9600[] = "!BR=S";
inline constexpr const char kBinary[] = "B", kAscii[] = "A", kRatePrefix[] = "R=";
inline constexpr const char kZeroOn[] = "ZN", kZeroReading[] = "ZR", kZeroOff[] = "ZF";
inline constexpr const char kAverageOn[] = "VN", kAverageOff[] = "VF", kAverageToggle[] = "V";
inline constexpr const char kSetResetOn[] = "TN", kSetResetOff[] = "TF", kSetResetToggle[] = "T";
inline constexpr const char kDefaults[] = "D", kRestore[] = "RST", kStore[] = "SP";
inline constexpr const char kQuery[] = "Q", kSerial[] = "#";
inline constexpr const char kSoftwareVersion[] = "F", kHardwareVersion[] = "H";
inline constexpr const char kContinuous[] = "C", kPoll[] = "P";
inline constexpr const char kSetPulse[] = "]S", kResetPulse[] = "]R", kSetResetPulse[] = "]";
}  // namespace cmd
namespace reply {
inline constexpr const char kOk[] = "OK";
inline constexpr const char kWriteOff[] = "WE OFF";   // table: "WE_OFF¬", a protected command
inline constexpr const char kReenter[] = "Re-enter";  // a command not understood
inline constexpr const char kBinaryOn[] = "BINARY ON", kAsciiOn[] = "ASCII ON";    // "BINARY_ON¬"
inline constexpr const char kZeroOn[] = "ZERO ON", kZeroOff[] = "ZERO OFF";        // ZN, ZF, ZR
inline constexpr const char kAverageOn[] = "AVG ON", kAverageOff[] = "AVG OFF";    // VN, VF, V
inline constexpr const char kSetResetOn[] = "S/R ON", kSetResetOff[] = "S/R OFF";  // TN, TF, T
inline constexpr const char kSet[] = "SET", kReset[] = "RST";  // ]S, ]R (and ], which alternates)
/// !BR: "OK" at the old rate, then this line at the new one ("BAUD=_19,200¬", "BAUD=_9600¬").
inline constexpr const char kBaud19200[] = "BAUD= 19,200", kBaud9600[] = "BAUD= 9600";
inline constexpr const char kIdFormat[] = "ID= %02d";  // "ID=_nn¬"
inline constexpr const char kSerialPrefix[] = "SER# ";
}  // namespace reply

/// One row of the datasheet's command table as the simulator implements it.
struct CommandRow {
  const char* command;  // after "*dd"; "R=nnn" stands for every rate, "ID=nn" for every ID
  bool write_enable;    // needs *ddWE first (else "WE OFF")
  const char* reply;    // its reply line(s), "|" between lines; "(none)": silent
};
/// The table, row by row in the datasheet's order (tests and docs/protocols.md read it).
extern const std::array<CommandRow, 31> kCommandTable;

/// The baud rate a "BAUD=..." line names (every spelling the datasheet prints: "BAUD= 9600",
/// "BAUD=_9600", "BAUD_9600", "BAUD=19,200", "BAUD= 19,200"); nullopt for any other line.
std::optional<int> parse_baud_reply(const std::string& line);

/// Factory settings (datasheet): 9600 baud, ASCII, 20 samples/s, device ID 00, set/reset on,
/// zero and averaging off.
inline constexpr int kFactoryBaud = 9600, kFactoryRateHz = 20, kFactoryId = 0;

enum class Format { kAscii, kBinary };
const char* format_name(Format f);
Format parse_format(const std::string& s);  // "ascii" | "binary"

struct Counts {
  int16_t x = 0, y = 0, z = 0;
};

/// Counts from a field in gauss, rounded and saturated at the +/-2 G range.
Counts counts_from_gauss(const std::array<double, 3>& field_gauss);
std::array<double, 3> gauss_from_counts(const Counts& c);

std::string encode_binary(const Counts& c);
std::string encode_ascii(const Counts& c);

struct DecoderStats {
  uint64_t bytes = 0;          // bytes fed
  uint64_t frames = 0;         // samples decoded
  uint64_t dropped_bytes = 0;  // bytes that belonged to no sample (garbage, torn frames, replies)
  uint64_t resyncs = 0;        // times frame sync was lost and searched for again
  uint64_t lines_skipped = 0;  // ASCII lines that were no sample (command replies)
};

struct DecodedSample {
  Counts counts;
  uint64_t end_offset;        // stream offset one past the sample's last byte
  uint64_t lines_before = 0;  // reply lines skipped in the stream before this sample
};

/// Stream decoder. Binary: a CR every 7 bytes is the rhythm it locks onto (a data byte may be 0x0D,
/// so a lone CR proves nothing); it needs three frames in rhythm to lock and resynchronises after a
/// torn frame. A frame is only ever judged by that rhythm and its CR, never by whether its bytes
/// happen to be printable (+2 G on all axes is "u0u0u0"): what is skipped while searching is the
/// tail of a text line (a frame candidate whose byte before it is text, not a line end) and the
/// device's own reply lines (the command table's texts). ASCII: CR-terminated lines, sign '+',
/// '-' or ' ', leading zeros or spaces.
class Decoder {
 public:
  explicit Decoder(Format format) : format_(format) {}
  void feed(const uint8_t* data, size_t n, std::vector<DecodedSample>& out);
  const DecoderStats& stats() const { return stats_; }
  Format format() const { return format_; }

 private:
  void feed_binary(std::vector<DecodedSample>& out);
  void feed_ascii(std::vector<DecodedSample>& out);
  bool frame_plausible(size_t at) const;
  bool frame_candidate(size_t at) const;
  size_t reply_line_at(size_t at) const;

  Format format_;
  std::vector<uint8_t> buf_;
  uint64_t buf_start_ = 0;  // stream offset of buf_[0]
  bool locked_ = false;
  bool after_line_end_ = true;  // the byte before buf_[0] ended a line (or the stream starts)
  DecoderStats stats_;
  static constexpr size_t kMaxLine = 128;  // an ASCII line longer than this is garbage
};

/// Parses one ASCII sample line (without its CR); nullopt if it is not a sample.
std::optional<Counts> parse_ascii_sample(const std::string& line);

/// A sample with its host receipt time on the shared clock.
struct TimedSample {
  double t_s;
  Counts counts;
};

/// Receipt times of the samples decoded from one chunk received at t_s (the driver's rule, shared
/// with replay so a capture decodes to exactly the samples the live run logged).
void stamp_chunk(const std::vector<DecodedSample>& dec, double t_s, double rate_hz,
                 std::vector<TimedSample>& out);

/// Receives every byte read from the port with its receipt time (raw capture).
using RawSink = std::function<void(const uint8_t* data, size_t n, double t_s)>;

class DeviceError : public Error {
 public:
  using Error::Error;
};

/// The driver: finds the unit wherever the last run (or anyone) left it, configures it, streams
/// samples, and gives it back as it was. Every reply is checked against the datasheet's text.
class Driver {
 public:
  Driver(const std::string& device_path, int baud, core::Clock& clock, RawSink raw);
  /// One unit of several on a shared RS-485 line (`port`), answering to `device_id`.
  Driver(std::shared_ptr<core::SerialPort> port, int device_id, core::Clock& clock, RawSink raw);

  /// Stops any output (ESC), lets what was already on the line arrive, and asks for the device
  /// ID, at the port's baud rate and then at the other one the device offers (9600 / 19200);
  /// throws DeviceError when nothing answers. The rate it answered at is the one it goes back to.
  int identify();
  /// Sets the output format and sample rate, each checked against the device's reply; first
  /// 19200 baud when the rate needs it, and a refusal when even 19200 cannot carry it intact.
  void configure(Format format, int rate_hz);
  /// !BR=F (19200) or !BR=S (9600): "OK" at the old rate, then this port, the "BAUD=" line at the
  /// new rate, and an ID query that proves both ends agree.
  void set_baud(int baud);
  int baud() const { return baud_; }
  /// A set/reset pulse (]); the next three samples are discarded (not valid, datasheet). Outside
  /// continuous output its reply (SET or RST) is read; within it, the decoder skips the line.
  void set_reset();
  /// One sample on request (P), outside continuous output.
  Counts read_one();
  /// ID=nn: the unit answers to nn from now on.
  void set_id(int id);
  void set_zero(bool on);            // ZN / ZF: ZERO ON / ZERO OFF
  void set_averaging(bool on);       // VN / VF: AVG ON / AVG OFF
  void set_auto_set_reset(bool on);  // TN / TF: S/R ON / S/R OFF
  void restore_defaults();           // D (volatile until store_settings)
  void store_settings();             // SP
  /// RST: the settings stored in the unit's EEPROM (what it powers up with) come back, its baud
  /// rate too; then the unit is found again at the rate identify() found it (or the other).
  void reload_stored_settings();
  std::string query_settings();    // Q: the device's text, not interpreted
  std::string serial_number();     // #: the text after "SER# "
  std::string software_version();  // F: the device's text
  std::string hardware_version();  // H: the device's text
  /// Samples discarded after set/reset pulses so far.
  uint64_t discarded_after_set_reset() const { return discarded_; }
  /// Starts continuous output.
  void start_continuous();
  /// On a shared line: checks that the unit answers to its device ID (ID=, addressed), sets the
  /// output format (no baud or rate change: the line and the poll decide those).
  void configure_polled(Format format, double rate_hz);
  /// Marks where polled samples begin in the capture.
  void start_polled();
  /// One sample on request (*ddP), through the same decoder and time stamping as a stream;
  /// appends what decoded (nothing until the decoder has locked, or if the unit was silent).
  void poll_sample(double deadline_s, std::vector<TimedSample>& out);
  /// Stops continuous output (ESC); what the unit had already sent still arrives (stream() reads
  /// it no more: the next command drains it first).
  void stop();
  /// Gives the unit back as identify() found it (its stored settings, reloaded: RST) when the
  /// run changed anything; never throws (teardown).
  void release() noexcept;
  /// Reads what arrived within timeout_ms and appends decoded samples. Throws core::SerialError
  /// when the port has gone.
  void poll(int timeout_ms, std::vector<TimedSample>& out);
  /// The same, waiting until deadline_s of the clock at the latest.
  void poll_until(double deadline_s, std::vector<TimedSample>& out);
  /// The port's descriptor: readable when something arrived.
  int fd() const { return port_->fd(); }
  /// The run reads this port no more (core::SerialPort::stop_listening).
  void stop_listening() noexcept { port_->stop_listening(); }
  const DecoderStats& stats() const { return decoder_.stats(); }
  /// Stream offset (bytes received so far) at which continuous output was started.
  uint64_t stream_start_offset() const { return stream_start_; }
  double seconds_since_last_sample() const;
  /// When the last sample (or the start of continuous output) was received, clock time.
  double last_sample_s() const { return last_sample_t_s_; }

 private:
  /// Sends "*dd" + cmd + CR after draining what was still arriving, and returns the first reply
  /// line (a sample line that was still in flight is skipped).
  std::string command(const std::string& cmd, int timeout_ms = 500);
  /// The next reply line, a sample line still in flight skipped; "" at the deadline. What arrived
  /// after it waits in pending_ for the next one.
  std::string read_line(double deadline_s);
  /// WE, then cmd, its reply checked against `want` (empty: any); WE OFF / Re-enter named.
  std::string write_command(const std::string& cmd, const std::string& want);
  /// Reads and discards until the line has been quiet for longer than a frame takes at this baud
  /// rate (or max_s has passed): samples sent before ESC land here, not in the next reply.
  void drain(double max_s = 0.5);
  std::string prefix() const;
  size_t read_some(uint8_t* buf, size_t n, double deadline_s, double* t_s);

  core::Clock& clock_;
  std::shared_ptr<core::SerialPort> port_;
  RawSink raw_;
  Decoder decoder_{Format::kAscii};
  int id_ = 99;
  int baud_;
  int found_baud_ = 0;  // where identify() found the unit: where release() leaves it
  bool changed_ = false;
  bool streaming_ = false;
  std::string pending_;  // bytes read after the last reply line
  int rate_hz_ = 20;
  double poll_rate_hz_ = 20;  // polled: how often this unit is asked
  int discard_ = 0;
  uint64_t discarded_ = 0;
  // A pulse sent within the stream: samples already on their way are good, those after its reply
  // line are not (pulse_lines_: the reply lines seen when it was sent; pulse_wait_: samples to
  // wait for the reply before discarding anyway).
  bool pulse_pending_ = false;
  uint64_t pulse_lines_ = 0;
  int pulse_wait_ = 0;
  uint64_t received_ = 0;
  uint64_t stream_start_ = 0;
  double last_sample_t_s_ = 0;
};

/// The simulator: the datasheet's command table (kCommandTable: write enable, A/B, R=, !BR=, T,
/// Z, V, Y/N, D, RST, SP, P, C, ESC, set/reset pulses, ID, Q, #, F, H) with its replies, and a
/// stream of field_gauss(t) (sensor frame, gauss) on its own sample grid on the shared clock. Its
/// UART (core::UartTx) sends at the line's baud rate after a 2 ms turnaround: a sample that does
/// not fit its 128-byte buffer is lost (counted), as from a device configured beyond what its line
/// carries; a driver at the wrong baud rate is not heard and receives garbage. A fresh unit is
/// as from the factory unless its Config says what it stored.
class Simulator {
 public:
  using FieldFn = std::function<std::array<double, 3>(double t_s)>;
  struct Config {
    int device_id = kFactoryId;
    std::string serial_number = "2300R-00417";
    Format format = Format::kAscii;  // stored settings (what it powers up with)
    int rate_hz = kFactoryRateHz;
    int baud = kFactoryBaud;
    std::string software_version = "HMR2300R SW 3.2";  // F and H: texts the datasheet leaves open
    std::string hardware_version = "HMR2300R HW 2.1";
    double frame_error_rate = 0;  // a noisy line: this fraction of frames arrive garbled
    uint64_t seed = 1;
  };
  /// The datasheet's turnaround: a reply begins about 2 ms after the command's CR.
  static constexpr double kTurnaroundS = 0.002;
  Simulator(core::Clock& clock, FieldFn field, Config config);
  /// One unit on a shared RS-485 line (it answers to config.device_id only, or to 99).
  Simulator(core::Clock& clock, FieldFn field, Config config, core::SharedLine& line);
  ~Simulator();
  void start();
  void stop();
  const std::string& device_path() const {
    return shared_ ? shared_->device_path() : pty_->slave_path();
  }
  /// Samples whose last byte has left the device (a sample still in its UART is not sent yet).
  uint64_t samples_sent() const { return samples_sent_.load(); }
  /// Samples the line had no room for.
  uint64_t samples_lost_to_line() const { return samples_lost_.load(); }
  /// Stops answering and sending: a dead device, for fault tests.
  void inject_dead(bool dead);

 private:
  struct Settings {
    Format format = Format::kAscii;
    int rate_hz = kFactoryRateHz;
    int baud = kFactoryBaud;
    bool zero = false, averaging = false, auto_set_reset = true;
  };
  Simulator(core::Clock& clock, FieldFn field, Config config, core::SharedLine* line);
  void run();
  void hear(const uint8_t* b, size_t n, int line_baud);
  void emit();
  void handle_line(const std::string& line, double at_s);
  void reply(const std::string& text, double at_s);
  void to_line(const std::string& bytes, int baud, double start_s);
  static constexpr int kSampleTag = 1;  // the UART's tag of a sample
  std::string query_text() const;
  Counts sample(double t_s);

  core::Clock& clock_;
  std::mutex m_;  // the device's state: commands (run) and output (emit) come from two threads
  FieldFn field_;
  Config cfg_;
  Settings cur_, stored_;                // volatile and EEPROM settings
  std::unique_ptr<core::PtyPair> pty_;   // its own line, or
  core::SharedLine* shared_ = nullptr;   // a multi-drop line it shares with other units
  std::unique_ptr<core::UartTx> tx_;     // its transmitter: a 128-byte buffer
  std::unique_ptr<core::Timer> output_;  // the next sample of continuous output
  core::Thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> dead_{false};
  std::atomic<uint64_t> samples_sent_{0}, samples_lost_{0};
  bool write_enabled_ = false;
  bool continuous_ = false;
  bool next_pulse_set_ = true;  // "]" alternates a set and a reset pulse
  double rx_free_s_ = 0;        // when the last byte heard had fully arrived (the host's line)
  double next_sample_s_ = 0;
  uint64_t sample_index_ = 0;
  double stream_t0_s_ = 0;
  Counts zero_, prev_;
  int pulse_bad_ = 0;
  std::string line_text_;
  uint64_t noise_state_;  // the noisy line's generator (splitmix64), seeded
};

}  // namespace hilbench::sensors::hmr2300r
