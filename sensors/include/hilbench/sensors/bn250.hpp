#pragma once
// BN-250 GNSS receiver (a u-blox M8 module): NMEA 0183 framing and parsing, the line reader used by
// the driver and by replay, and the simulator that serves a static site on a pty.
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <deque>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/serial.hpp"
#include "hilbench/sensors/gnss.hpp"

namespace hilbench::sensors::bn250 {

/// XOR of every byte between '$' and '*'.
uint8_t nmea_checksum(const std::string& body);
/// "$" + body + "*HH\r\n".
std::string nmea_sentence(const std::string& body);

using Fix = GnssFix;

/// The sentence types the parser reads, in alphabetical order (the order of summary()).
enum class SentenceType : uint8_t { kGga, kGll, kGsa, kGsv, kRmc, kTxt, kVtg, kZda, kCount };
inline constexpr std::array<std::string_view, 8> kSentenceNames = {"GGA", "GLL", "GSA", "GSV",
                                                                   "RMC", "TXT", "VTG", "ZDA"};

struct ParserStats {
  uint64_t bytes = 0;
  uint64_t sentences = 0;      // with a good checksum
  uint64_t bad_checksum = 0;   // counted, not used
  uint64_t unknown = 0;        // good checksum, sentence type not used
  uint64_t malformed = 0;      // good checksum, known type, fields that make no sense (not used)
  uint64_t dropped_bytes = 0;  // bytes outside any sentence (line ends between sentences are not)
  uint64_t fixes = 0;
  /// Good sentences by type, any talker (indexed by SentenceType).
  std::array<uint64_t, static_cast<size_t>(SentenceType::kCount)> by_type{};
  /// Good sentences of one type by name ("GSV"); 0 for a name the parser does not read.
  uint64_t of_type(std::string_view name) const;
  std::string summary() const;  // "GGA 23, GLL 23, GSA 44, ..."
};

/// Line reader + parser for NMEA 0183 4.0 and 4.10/4.11: GGA, RMC, VTG, GSA, GSV, GLL, ZDA, TXT
/// from any talker (GN, GP, GL, GA, GB, ...). Sentences are merged into one Fix per epoch by their
/// time tag (GGA, RMC, GLL, ZDA carry one; VTG, GSA, GSV join the epoch they arrive in): receivers
/// differ in their order (a u-blox M8 sends RMC, VTG, GGA, GSA, GSV, GLL), so an epoch ends when a
/// new time tag arrives, or at once on the sentence that ended the previous epoch.
class NmeaParser {
 public:
  void feed(const uint8_t* data, size_t n, double t_s, std::vector<Fix>& out);
  /// Ends the epoch being assembled (end of a capture).
  void flush(std::vector<Fix>& out);
  const ParserStats& stats() const { return stats_; }
  /// Date (YYYY-MM-DD) of the last RMC or ZDA, empty before one arrived.
  const std::string& date() const { return date_; }
  /// TXT messages received (the last 32), e.g. "02 ANTSTATUS=OK".
  const std::deque<std::string>& texts() const { return texts_; }

  static constexpr size_t kMaxSentence = 256;  // receivers exceed NMEA's 82, but not by this much

 private:
  // The sentence's text between '$' and the line end, checksum included.
  void sentence(std::string_view s, double t_s, std::vector<Fix>& out);
  void close_epoch(std::vector<Fix>& out);
  std::string line_;  // a sentence torn across two reads (one that arrives whole is read in place)
  bool in_sentence_ = false;
  std::string date_;
  // The epoch being assembled.
  bool epoch_open_ = false;
  std::string epoch_time_;  // hhmmss.ss of its time tag, empty before one arrived
  bool epoch_position_ = false;
  bool epoch_gga_ = false;
  uint64_t epoch_last_ = 0;    // key of its last sentence ("GNGLL" as a number), 0: none
  uint64_t epoch_closer_ = 0;  // key of the sentence that ended the previous epoch
  std::array<uint16_t, 16> gsv_talkers_{};  // talkers whose GSV counted this epoch
  size_t n_gsv_talkers_ = 0;
  Fix fix_;
  std::deque<std::string> texts_;
  std::array<std::string_view, 18> fields_;  // the sentence being parsed: the fields read
  ParserStats stats_;
};

/// UBX: 0xB5 0x62, class, id, length (LE), payload, CK_A CK_B over class..payload (8-bit Fletcher).
std::string ubx_frame(uint8_t cls, uint8_t id, const std::string& payload);

/// UBX message classes and ids (u-blox 8 / M8 receiver description), one definition for the
/// parser, the driver and the simulator.
namespace ubx {
inline constexpr uint8_t kClsNav = 0x01, kNavPosecef = 0x01, kNavPosllh = 0x02, kNavStatus = 0x03,
                         kNavDop = 0x04, kNavSol = 0x06, kNavPvt = 0x07, kNavVelecef = 0x11,
                         kNavTimeGps = 0x20, kNavTimeUtc = 0x21, kNavTimeLs = 0x26,
                         kNavSvinfo = 0x30, kNavSat = 0x35, kNavEoe = 0x61;
inline constexpr uint8_t kClsAck = 0x05, kAckNak = 0x00, kAckAck = 0x01;
inline constexpr uint8_t kClsCfg = 0x06, kCfgPrt = 0x00, kCfgMsg = 0x01, kCfgInf = 0x02,
                         kCfgRst = 0x04, kCfgRate = 0x08, kCfgCfg = 0x09, kCfgNmea = 0x17,
                         kCfgNav5 = 0x24, kCfgGnss = 0x3E;
inline constexpr uint8_t kClsMon = 0x0A, kMonVer = 0x04, kMonHw = 0x09;
// NMEA messages switched by CFG-MSG (class 0xF0).
inline constexpr uint8_t kClsNmea = 0xF0, kNmeaGga = 0x00, kNmeaGll = 0x01, kNmeaGsa = 0x02,
                         kNmeaGsv = 0x03, kNmeaRmc = 0x04, kNmeaVtg = 0x05, kNmeaZda = 0x08;
// CFG-PRT: the protocols a port takes in and sends (inProtoMask, outProtoMask).
inline constexpr uint16_t kProtoUbx = 0x0001, kProtoNmea = 0x0002, kProtoRtcm = 0x0004;
inline constexpr uint8_t kPortUart1 = 1;
}  // namespace ubx

struct UbxStats {
  uint64_t frames = 0;        // good checksum
  uint64_t bad_checksum = 0;  // counted, not used
  uint64_t too_long = 0;      // declared length beyond kMaxPayload: a false sync
  uint64_t nav_pvt = 0, nav_sol = 0, nav_posllh = 0, ack = 0, nak = 0, other = 0;
};

/// One parser for a mixed stream: UBX frames where the 0xB5 0x62 sync starts one, NMEA elsewhere.
/// NAV-PVT gives a full fix (UTC time, lat/lon, HAE and MSL, NED velocity, fix type, satellites,
/// pDOP); NAV-SOL one from ECEF position and velocity (GPS time less 18 leap seconds; no MSL
/// height); NAV-POSLLH a position; ACK/NAK are counted (last_ack() says for which message).
class GnssStreamParser {
 public:
  void feed(const uint8_t* data, size_t n, double t_s, std::vector<Fix>& out);
  /// Ends the NMEA epoch being assembled (end of a capture).
  void flush(std::vector<Fix>& out) { nmea_.flush(out); }
  const ParserStats& nmea_stats() const { return nmea_.stats(); }
  const NmeaParser& nmea() const { return nmea_; }
  const UbxStats& ubx_stats() const { return ubx_; }
  /// The last ACK or NAK seen: the class and id it answers, and which (sequence counts them).
  struct Ack {
    uint8_t cls = 0, id = 0;
    bool ack = false;
    uint64_t seq = 0;
  };
  const Ack& last_ack() const { return last_ack_; }
  /// The last CFG-PRT seen (the answer to a poll): its port and baud rate.
  struct Port {
    uint8_t port_id = 0;
    uint32_t baud = 0;
    uint64_t seq = 0;
  };
  const Port& last_port() const { return last_port_; }
  /// The last MON-VER seen: software and hardware versions and the extension strings.
  struct Version {
    std::string software, hardware;
    std::vector<std::string> extensions;
    uint64_t seq = 0;
  };
  const Version& last_version() const { return last_version_; }

 private:
  void frame(uint8_t cls, uint8_t id, const std::vector<uint8_t>& p, double t_s,
             std::vector<Fix>& out);
  static constexpr size_t kMaxPayload = 1024;  // NAV-SAT with many satellites stays well under this
  NmeaParser nmea_;
  UbxStats ubx_;
  std::vector<uint8_t> buf_;  // a UBX frame being assembled (from its sync bytes on)
  bool sync1_ = false;
  Ack last_ack_;
  Port last_port_;
  Version last_version_;
};

/// Driver: opens the port and returns fixes as they arrive; every byte goes to the raw sink.
class DeviceError : public Error {
 public:
  using Error::Error;
};

class Driver {
 public:
  using RawSink = std::function<void(const uint8_t* data, size_t n, double t_s)>;
  Driver(const std::string& device_path, int baud, core::Clock& clock, RawSink raw);
  void poll(int timeout_ms, std::vector<Fix>& out);
  /// Reads what arrives until deadline_s of the clock at the latest (returns after one read).
  void poll_until(double deadline_s, std::vector<Fix>& out);
  /// Ends the NMEA epoch being assembled.
  void flush(std::vector<Fix>& out) { parser_.flush(out); }
  /// UBX CFG-RATE to rate_hz (1..10), checked against the receiver's ACK; throws DeviceError naming
  /// a NAK or silence. Fixes that arrive meanwhile go to `out`.
  void configure_rate(int rate_hz, std::vector<Fix>& out);
  /// UBX CFG-PRT: the receiver's UART1 to `baud`, UBX and NMEA in and out (ACK at the old rate),
  /// then this port, then a CFG-PRT poll answered at the new rate; throws DeviceError naming what
  /// did not happen.
  void set_baud(int baud, std::vector<Fix>& out);
  /// UBX CFG-MSG: message cls/id every `rate` epochs (0: off), ACK checked.
  void enable_message(uint8_t cls, uint8_t id, uint8_t rate, std::vector<Fix>& out);
  /// NAV-PVT on, the NMEA position messages off.
  void use_ubx(std::vector<Fix>& out);
  /// The NMEA set on (GGA, GLL, GSA, GSV, RMC, VTG every epoch), NAV-PVT off.
  void use_nmea(std::vector<Fix>& out);
  /// Finds the rate the receiver talks at: `prefer` first, then the port's, then every other rate
  /// a u-blox M8 offers. At each it polls MON-VER and listens for a UBX frame or two NMEA
  /// sentences with good checksums (2.2 s at most: one epoch at 1 Hz and its transmission); the
  /// port stays at the rate found. Throws DeviceError naming the rates tried.
  int find_baud(std::vector<Fix>& out, const std::vector<int>& prefer = {});
  /// MON-VER: "ROM CORE 3.01 (107888), hardware 00080000, PROTVER=18.00, ..." (empty when the
  /// receiver does not answer it within 1 s).
  std::string identify(std::vector<Fix>& out);
  /// CFG-CFG load when this driver changed anything: the configuration the receiver saved (its
  /// power-up one) comes back, its baud rate too, and the port finds it (the rate it was opened at
  /// first, then 9600); never throws (teardown).
  void release() noexcept;
  int baud() const { return baud_; }
  /// The port's descriptor: readable when something arrived.
  int fd() const { return port_.fd(); }
  /// The run reads this port no more (core::SerialPort::stop_listening).
  void stop_listening() noexcept { port_.stop_listening(); }
  const ParserStats& stats() const { return parser_.nmea_stats(); }
  const UbxStats& ubx_stats() const { return parser_.ubx_stats(); }

 private:
  void send_cfg(uint8_t id, const std::string& payload, const std::string& what,
                std::vector<Fix>& out);
  core::Clock& clock_;
  core::SerialPort port_;
  RawSink raw_;
  int baud_;
  int opened_baud_;     // the rate the port was opened at (the station's setting)
  int found_baud_ = 0;  // where find_baud() first found the receiver
  bool changed_ = false;
  GnssStreamParser parser_;  // NMEA by default; UBX where the receiver is configured for it
};

using Site = GnssSite;

/// Where the receiver of `site` is at simulated time t_s.
struct Position {
  double lat_deg, lon_deg, alt_msl_m;
};
Position position_at(const Site& site, double t_s);

/// The messages a receiver sends each epoch (CFG-MSG class 0xF0 switches the NMEA ones).
struct NmeaSet {
  bool gga = true, rmc = true, vtg = true, gsa = true, gsv = true, gll = true, zda = false;
};

/// What a receiver knows at one epoch: every message it sends is built from this.
struct Epoch {
  int year = 0, month = 0, day = 0, hh = 0, mm = 0;
  double ss = 0;       // seconds of the minute, fraction included
  int64_t gps_ms = 0;  // GPS time since the GPS epoch (1980-01-06), ms
  double lat_deg = 0, lon_deg = 0, alt_msl_m = 0, geoid_sep_m = 0;
  double vn_mps = 0, ve_mps = 0, vd_mps = 0;
  bool fix = true;  // a 3D fix (else no fix: position fields as last known, flags say so)
  int num_sv = 12;
  double h_acc_m = 0, v_acc_m = 0, s_acc_mps = 0, t_acc_ns = 0;
  double ttff_s = 0, since_start_s = 0;  // NAV-STATUS
  double speed_mps() const;
  double course_deg() const;  // 0 when not moving
};
/// The epoch of `site` at simulated time t_s with no error and a fix (the truth).
Epoch epoch_at(const Site& site, double t_s);

/// The satellites the simulated receiver tracks (its GSV and NAV-SAT): GPS 02..31 and GLONASS
/// 66..76 (NMEA numbers), elevation, azimuth, C/N0, and whether the solution uses each.
struct SatelliteView {
  uint8_t gnss_id;  // UBX: 0 GPS, 6 GLONASS
  uint8_t sv_id;    // UBX: the system's own number
  int nmea_prn;
  int elev_deg, azim_deg, cno_dbhz;
  bool used;
};
const std::vector<SatelliteView>& simulated_satellites();

/// NMEA sentences of one epoch, in a u-blox M8's order: RMC, VTG, GGA, GSA, GSV, GLL, ZDA.
std::string nmea_epoch(const Epoch& e, const NmeaSet& set = {});
/// Epoch sentences for the site at simulated time t_s (the truth; exposed for tests and golden
/// files).
std::string epoch_sentences(const Site& site, double t_s, const NmeaSet& set = {});
/// UBX payloads of one epoch (u-blox M8 receiver description, UBX-13003221).
std::string nav_pvt_payload(const Epoch& e);      // 01 07, 92 bytes
std::string nav_sol_payload(const Epoch& e);      // 01 06, 52 bytes
std::string nav_posllh_payload(const Epoch& e);   // 01 02, 28 bytes
std::string nav_status_payload(const Epoch& e);   // 01 03, 16 bytes
std::string nav_dop_payload(const Epoch& e);      // 01 04, 18 bytes
std::string nav_timeutc_payload(const Epoch& e);  // 01 21, 20 bytes
std::string nav_sat_payload(const Epoch& e);      // 01 35, 8 + 12 per satellite
std::string nav_posecef_payload(const Epoch& e);  // 01 01, 20 bytes
std::string nav_velecef_payload(const Epoch& e);  // 01 11, 20 bytes
std::string nav_timegps_payload(const Epoch& e);  // 01 20, 16 bytes
std::string nav_timels_payload(const Epoch& e);   // 01 26, 24 bytes
std::string nav_svinfo_payload(const Epoch& e);   // 01 30, 8 + 12 per channel
std::string nav_pvt_payload(const Site& site, double t_s);
std::string nav_sol_payload(const Site& site, double t_s);
/// $PUBX,00 (position) and $PUBX,04 (time) as a u-blox receiver answers their polls.
std::string pubx_position(const Epoch& e);
std::string pubx_time(const Epoch& e);

/// What the simulated receiver says it is (MON-VER, the power-up $GPTXT banner): a u-blox M8030
/// with ROM 3.01, as on Beitian's BN-series modules.
struct ReceiverIdentity {
  std::string software = "ROM CORE 3.01 (107888)";
  std::string hardware = "00080000";
  std::vector<std::string> extensions = {"FWVER=SPG 3.01", "PROTVER=18.00", "GPS;GLO;GAL;BDS",
                                         "SBAS;IMES;QZSS", "GNSS OTP=GPS;GLO"};
};

/// Simulator of a u-blox M8 receiver (the BN-250's chip) on a pty, as gpsd, ubxtool or a u-center
/// style tool finds it (docs/protocols.md lists what it models):
/// - power-up: 9600 baud, UBX + NMEA in and out, NMEA RMC/VTG/GGA/GSA/GSV/GLL at 1 Hz, the $GPTXT
///   banner; the configuration is volatile (CFG-CFG saves it, and loads it back);
/// - UBX: CFG-PRT/RATE/MSG/NAV5/GNSS/NMEA/INF set (ACK) or polled with an empty payload (the
///   current configuration, then ACK), CFG-CFG, CFG-RST (no ACK: it restarts, loses the fix and
///   regains it after a time to first fix); MON-VER and MON-HW polls; NAV-PVT, NAV-SOL,
///   NAV-POSLLH, NAV-POSECEF, NAV-VELECEF, NAV-STATUS, NAV-DOP, NAV-TIMEGPS, NAV-TIMEUTC,
///   NAV-TIMELS, NAV-SVINFO, NAV-SAT, NAV-EOE polled or sent every N epochs as CFG-MSG sets them
///   (a message it does not send is refused, not acknowledged); outProtoMask and inProtoMask;
/// - NMEA in: $PUBX,00 and $PUBX,04 polls answered;
/// - its UART (core::UartTx): paced at the port's baud rate, a 4 kB buffer (whole messages lost
/// when the
///   output outruns the line), garbage to a port at another rate, nothing to a closed one.
/// The time is the simulated clock's: site.date + start_utc_s at t = 0.
class Simulator final : public SimulatedGnss {
 public:
  Simulator(core::Clock& clock, Site site, int rate_hz = 1, uint64_t seed = 1,
            ReceiverIdentity id = {});
  ~Simulator() override;
  void start() override;
  void stop() override;
  const std::string& device_path() const override { return pty_.slave_path(); }
  void inject_dead(bool dead) override { dead_ = dead; }
  int baud() const override;
  /// Bytes that did not fit the line (whole messages).
  uint64_t bytes_lost_to_line() const;
  /// Restarts so far (CFG-RST).
  uint64_t restarts() const { return restarts_.load(); }

  struct Config;  // the receiver's configuration (bn250_sim.cpp)

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  core::PtyPair pty_;
  core::Clock& clock_;
  core::Thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> dead_{false};
  std::atomic<uint64_t> restarts_{0};
  void run();
};

}  // namespace hilbench::sensors::bn250
