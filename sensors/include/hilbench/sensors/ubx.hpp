#pragma once
// u-blox UBX: frame layout, the message ids this project reads and sends (u-blox 8 / M8 receiver
// description, UBX-13003221), and the parser of a u-blox port's mixed stream (UBX and NMEA).
#include <cstdint>
#include <string>
#include <vector>

#include "hilbench/sensors/gnss.hpp"
#include "hilbench/sensors/nmea.hpp"

namespace hilbench::sensors::ubx {

/// UBX: 0xB5 0x62, class, id, length (LE), payload, CK_A CK_B over class..payload (8-bit Fletcher).
std::string frame(uint8_t cls, uint8_t id, const std::string& payload);

/// UBX message classes and ids (u-blox 8 / M8 receiver description), one definition for the
/// parser, the driver and the simulator.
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

struct Stats {
  uint64_t frames = 0;        // good checksum
  uint64_t bad_checksum = 0;  // counted, not used
  uint64_t too_long = 0;      // declared length beyond kMaxPayload: a false sync
  uint64_t nav_pvt = 0, nav_sol = 0, nav_posllh = 0, ack = 0, nak = 0, other = 0;
};

/// One parser for a mixed stream: UBX frames where the 0xB5 0x62 sync starts one, NMEA elsewhere.
/// NAV-PVT gives a full fix (UTC time, lat/lon, HAE and MSL, NED velocity, fix type, satellites,
/// pDOP); NAV-SOL one from ECEF position and velocity (GPS time less 18 leap seconds; no MSL
/// height); NAV-POSLLH a position; ACK/NAK are counted (last_ack() says for which message).
class StreamParser {
 public:
  void feed(const uint8_t* data, size_t n, double t_s, std::vector<GnssFix>& out);
  /// Ends the NMEA epoch being assembled (end of a capture).
  void flush(std::vector<GnssFix>& out) { nmea_.flush(out); }
  const nmea::Stats& nmea_stats() const { return nmea_.stats(); }
  const nmea::Parser& nmea() const { return nmea_; }
  const Stats& ubx_stats() const { return ubx_; }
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
             std::vector<GnssFix>& out);
  static constexpr size_t kMaxPayload = 1024;  // NAV-SAT with many satellites stays well under this
  nmea::Parser nmea_;
  Stats ubx_;
  std::vector<uint8_t> buf_;  // a UBX frame being assembled (from its sync bytes on)
  bool sync1_ = false;
  Ack last_ack_;
  Port last_port_;
  Version last_version_;
};

}  // namespace hilbench::sensors::ubx
