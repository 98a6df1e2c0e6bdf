#pragma once
// BN-250 GNSS receiver (a u-blox M8 module): the driver (finds the baud rate, configures the
// receiver over UBX, reads fixes through ubx::StreamParser) and the simulator of a receiver on a
// pty. The protocols themselves are in nmea.hpp and ubx.hpp.
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/serial.hpp"
#include "hilbench/sensors/gnss.hpp"
#include "hilbench/sensors/nmea.hpp"
#include "hilbench/sensors/ubx.hpp"

namespace hilbench::sensors::bn250 {

using Fix = GnssFix;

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
  const nmea::Stats& stats() const { return parser_.nmea_stats(); }
  const ubx::Stats& ubx_stats() const { return parser_.ubx_stats(); }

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
  ubx::StreamParser parser_;  // NMEA by default; UBX where the receiver is configured for it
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
