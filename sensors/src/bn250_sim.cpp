// The BN-250's receiver (a u-blox M8030) as a simulator: its epochs (NMEA and UBX built from one
// Epoch), its configuration, and its answers to what gpsd, ubxtool or a u-center style tool sends.
// Message layouts: u-blox 8 / M8 Receiver Description incl. Protocol Specification, UBX-13003221
// (protocol 15..23.01); what it leaves open is listed in docs/protocols.md.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <random>

#include <GeographicLib/Geocentric.hpp>
#include <GeographicLib/LocalCartesian.hpp>

#include "gnss_time.hpp"
#include "hilbench/sensors/bn250.hpp"

namespace hilbench::sensors::bn250 {

using gnss_time::civil_from_days;
using gnss_time::days_from_civil;
using gnss_time::kGpsEpochDays;
using gnss_time::kGpsUtcLeapSeconds;

namespace {

template <typename T>
void put_le(std::string& p, size_t at, T v) {
  const auto u = static_cast<std::make_unsigned_t<T>>(v);
  for (size_t i = 0; i < sizeof(T); ++i) p[at + i] = static_cast<char>((u >> (8 * i)) & 0xFF);
}

template <typename T>
T get_le(const std::vector<uint8_t>& p, size_t at) {
  std::make_unsigned_t<T> u = 0;
  for (size_t i = 0; i < sizeof(T); ++i)
    u = static_cast<std::make_unsigned_t<T>>(
        u | (static_cast<std::make_unsigned_t<T>>(p[at + i]) << (8 * i)));
  return static_cast<T>(u);
}

int32_t round_i32(double v) {
  return static_cast<int32_t>(std::lround(v));
}
uint32_t round_u32(double v) {
  return static_cast<uint32_t>(std::llround(std::max(0.0, v)));
}

constexpr double kDeg = M_PI / 180.0;
// The dilutions of the simulated constellation (GSA, NAV-DOP, NAV-PVT).
constexpr double kPdop = 1.52, kHdop = 0.91, kVdop = 1.22, kGdop = 1.75, kTdop = 0.86, kNdop = 0.60,
                 kEdop = 0.68;

}  // namespace

double Epoch::speed_mps() const {
  return std::hypot(vn_mps, ve_mps);
}

double Epoch::course_deg() const {
  if (speed_mps() == 0) return 0;
  const double c = std::atan2(ve_mps, vn_mps) / kDeg;
  return c < 0 ? c + 360.0 : c;
}

Position position_at(const Site& site, double t_s) {
  if (site.vn_mps == 0 && site.ve_mps == 0 && site.vu_mps == 0)
    return {site.lat_deg, site.lon_deg, site.alt_msl_m};
  const GeographicLib::LocalCartesian enu(site.lat_deg, site.lon_deg,
                                          site.alt_msl_m + site.geoid_sep_m);
  Position p{};
  double h = 0;
  enu.Reverse(site.ve_mps * t_s, site.vn_mps * t_s, site.vu_mps * t_s, p.lat_deg, p.lon_deg, h);
  p.alt_msl_m = h - site.geoid_sep_m;  // the geoid separation of the site, over a short track
  return p;
}

Epoch epoch_at(const Site& site, double t_s) {
  Epoch e;
  const int y = std::atoi(site.date.substr(0, 4).c_str());
  const auto m = static_cast<unsigned>(std::atoi(site.date.substr(5, 2).c_str()));
  const auto d = static_cast<unsigned>(std::atoi(site.date.substr(8, 2).c_str()));
  // The day and the time of day at t_s: a run may pass midnight.
  const double utc_s = site.start_utc_s + t_s;
  const double day_offset = std::floor(utc_s / 86400.0);
  const double tod_s = utc_s - day_offset * 86400.0;
  const int64_t days = days_from_civil(y, m, d) + static_cast<int64_t>(day_offset);
  const auto c = civil_from_days(days);
  e.year = static_cast<int>(c.year), e.month = static_cast<int>(c.month);
  e.day = static_cast<int>(c.day);
  e.hh = static_cast<int>(tod_s / 3600);
  e.mm = static_cast<int>(std::fmod(tod_s, 3600) / 60);
  e.ss = std::fmod(tod_s, 60.0);
  e.gps_ms =
      (days - kGpsEpochDays) * 86'400'000 + std::llround((tod_s + kGpsUtcLeapSeconds) * 1000.0);
  const Position p = position_at(site, t_s);
  e.lat_deg = p.lat_deg, e.lon_deg = p.lon_deg, e.alt_msl_m = p.alt_msl_m;
  e.geoid_sep_m = site.geoid_sep_m;
  e.vn_mps = site.vn_mps, e.ve_mps = site.ve_mps, e.vd_mps = -site.vu_mps;
  e.h_acc_m = site.errors.h_sigma_m, e.v_acc_m = site.errors.v_sigma_m;
  e.s_acc_mps = site.errors.speed_sigma_mps, e.t_acc_ns = site.errors.t_sigma_ns;
  e.since_start_s = t_s;
  return e;
}

const std::vector<SatelliteView>& simulated_satellites() {
  // Ten GPS satellites (nine used) and three GLONASS, as a roof antenna in Beijing sees them.
  static const std::vector<SatelliteView> sats = {
      {0, 2, 2, 38, 284, 41, true},   {0, 5, 5, 71, 33, 45, true},
      {0, 12, 12, 26, 97, 38, true},  {0, 13, 13, 45, 207, 43, true},
      {0, 15, 15, 30, 156, 40, true}, {0, 18, 18, 12, 318, 33, true},
      {0, 20, 20, 55, 121, 44, true}, {0, 25, 25, 20, 45, 36, true},
      {0, 29, 29, 64, 288, 46, true}, {0, 31, 31, 5, 190, 0, false},
      {6, 2, 66, 35, 70, 35, true},   {6, 3, 67, 58, 342, 40, true},
      {6, 12, 76, 41, 58, 37, true}};
  return sats;
}

// ------------------------------------------------------------------------------------ NMEA

namespace {

std::string nmea_gsv(const char* talker, uint8_t gnss_id) {
  std::vector<const SatelliteView*> sv;
  for (const auto& s : simulated_satellites())
    if (s.gnss_id == gnss_id) sv.push_back(&s);
  std::string out;
  const size_t msgs = (sv.size() + 3) / 4;
  char b[160];
  for (size_t m = 0; m < msgs; ++m) {
    std::snprintf(b, sizeof b, "%sGSV,%zu,%zu,%02zu", talker, msgs, m + 1, sv.size());
    std::string body = b;
    for (size_t i = 4 * m; i < std::min(sv.size(), 4 * m + 4); ++i) {
      const auto& s = *sv[i];
      std::snprintf(b, sizeof b, ",%02d,%02d,%03d,", s.nmea_prn, s.elev_deg, s.azim_deg);
      body += b;
      if (s.cno_dbhz > 0) body += std::to_string(s.cno_dbhz);
    }
    out += nmea::sentence(body);
  }
  return out;
}

std::string nmea_gsa(uint8_t gnss_id, bool fix) {
  std::string body = std::string("GNGSA,A,") + (fix ? "3" : "1");
  int n = 0;
  if (fix)
    for (const auto& s : simulated_satellites())
      if (s.gnss_id == gnss_id && s.used) {
        char b[8];
        std::snprintf(b, sizeof b, ",%02d", s.nmea_prn);
        body += b;
        ++n;
      }
  for (; n < 12; ++n) body += ",";
  char b[48];
  if (fix)
    std::snprintf(b, sizeof b, ",%.2f,%.2f,%.2f", kPdop, kHdop, kVdop);
  else
    std::snprintf(b, sizeof b, ",99.99,99.99,99.99");
  return nmea::sentence(body + b);
}

std::string dm(double deg, int width) {
  const double a = std::abs(deg);
  const int d = static_cast<int>(a);
  char b[24];
  std::snprintf(b, sizeof b, "%0*d%08.5f", width, d, (a - d) * 60.0);
  return b;
}

}  // namespace

std::string nmea_epoch(const Epoch& e, const NmeaSet& set) {
  const double kn = e.speed_mps() / 0.514444, kmh = e.speed_mps() * 3.6;
  char course[16] = "";
  if (e.speed_mps() > 0) std::snprintf(course, sizeof course, "%.2f", e.course_deg());
  char time[16];
  std::snprintf(time, sizeof time, "%02d%02d%05.2f", e.hh, e.mm, e.ss);
  const std::string lat =
      e.fix ? dm(e.lat_deg, 2) + (e.lat_deg < 0 ? ",S" : ",N") : std::string(",");
  const std::string lon =
      e.fix ? dm(e.lon_deg, 3) + (e.lon_deg < 0 ? ",W" : ",E") : std::string(",");
  char ddmmyy[8];
  std::snprintf(ddmmyy, sizeof ddmmyy, "%02d%02d%02d", e.day, e.month, e.year % 100);
  char b[192];
  std::string out;
  if (set.rmc) {
    if (e.fix)
      std::snprintf(b, sizeof b, "GNRMC,%s,A,%s,%s,%.3f,%s,%s,,,A", time, lat.c_str(), lon.c_str(),
                    kn, course, ddmmyy);
    else
      std::snprintf(b, sizeof b, "GNRMC,%s,V,,,,,,,%s,,,N", time, ddmmyy);
    out += nmea::sentence(b);
  }
  if (set.vtg) {
    if (e.fix)
      std::snprintf(b, sizeof b, "GNVTG,%s,T,,M,%.3f,N,%.3f,K,A", course, kn, kmh);
    else
      std::snprintf(b, sizeof b, "GNVTG,,,,,,,,,N");
    out += nmea::sentence(b);
  }
  if (set.gga) {
    if (e.fix)
      std::snprintf(b, sizeof b, "GNGGA,%s,%s,%s,1,%02d,%.2f,%.1f,M,%.1f,M,,", time, lat.c_str(),
                    lon.c_str(), e.num_sv, kHdop, e.alt_msl_m, e.geoid_sep_m);
    else
      std::snprintf(b, sizeof b, "GNGGA,%s,,,,,0,00,99.99,,,,,,", time);
    out += nmea::sentence(b);
  }
  if (set.gsa) {
    out += nmea_gsa(0, e.fix);
    out += nmea_gsa(6, e.fix);
  }
  if (set.gsv) {
    out += nmea_gsv("GP", 0);
    out += nmea_gsv("GL", 6);
  }
  if (set.gll) {
    std::snprintf(b, sizeof b, "GNGLL,%s,%s,%s,%s", lat.c_str(), lon.c_str(), time,
                  e.fix ? "A,A" : "V,N");
    out += nmea::sentence(b);
  }
  if (set.zda) {
    std::snprintf(b, sizeof b, "GNZDA,%s,%02d,%02d,%04d,00,00", time, e.day, e.month, e.year);
    out += nmea::sentence(b);
  }
  return out;
}

std::string epoch_sentences(const Site& site, double t_s, const NmeaSet& set) {
  return nmea_epoch(epoch_at(site, t_s), set);
}

std::string pubx_position(const Epoch& e) {
  char b[200];
  char time[16];
  std::snprintf(time, sizeof time, "%02d%02d%05.2f", e.hh, e.mm, e.ss);
  const double hae = e.alt_msl_m + e.geoid_sep_m;
  // Accuracies in metres, speed in km/h, vertical velocity up positive in m/s... as u-blox
  // prints them: NavStat G3 (3D), NF (no fix).
  std::snprintf(b, sizeof b,
                "PUBX,00,%s,%s,%c,%s,%c,%.3f,%s,%.1f,%.1f,%.3f,%.2f,%.3f,,%.2f,%.2f,%.2f,%d,0,0,",
                time, dm(e.lat_deg, 2).c_str(), e.lat_deg < 0 ? 'S' : 'N', dm(e.lon_deg, 3).c_str(),
                e.lon_deg < 0 ? 'W' : 'E', hae, e.fix ? "G3" : "NF", e.fix ? e.h_acc_m : 9999.0,
                e.fix ? e.v_acc_m : 9999.0, e.speed_mps() * 3.6, e.course_deg(), -e.vd_mps, kHdop,
                kVdop, kTdop, e.fix ? e.num_sv : 0);
  return nmea::sentence(b);
}

std::string pubx_time(const Epoch& e) {
  char b[160];
  const double tow_s = static_cast<double>(e.gps_ms % 604'800'000) / 1000.0 - kGpsUtcLeapSeconds;
  const int64_t week = e.gps_ms / 604'800'000;
  const int tow_h = static_cast<int>(tow_s / 3600) % 24, tow_m = static_cast<int>(tow_s / 60) % 60;
  std::snprintf(b, sizeof b,
                "PUBX,04,%02d%02d%05.2f,%02d%02d%02d,%02d%02d%05.2f,%lld,%dD,0,0.000,%d,", e.hh,
                e.mm, e.ss, e.day, e.month, e.year % 100,
                static_cast<int>(tow_s / 3600) >= 24 ? tow_h : static_cast<int>(tow_s / 3600),
                tow_m, std::fmod(tow_s, 60.0), static_cast<long long>(week), kGpsUtcLeapSeconds,
                static_cast<int>(std::lround(e.t_acc_ns)));
  return nmea::sentence(b);
}

// ------------------------------------------------------------------------------------- UBX

namespace {
uint32_t itow(const Epoch& e) {
  return static_cast<uint32_t>(e.gps_ms % 604'800'000);
}
uint8_t fix_type(const Epoch& e) {
  return e.fix ? 3 : 0;
}
}  // namespace

std::string nav_pvt_payload(const Epoch& e) {
  std::string p(92, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  put_le<uint16_t>(p, 4, static_cast<uint16_t>(e.year));
  p[6] = static_cast<char>(e.month);
  p[7] = static_cast<char>(e.day);
  p[8] = static_cast<char>(e.hh);
  p[9] = static_cast<char>(e.mm);
  const int whole_s = static_cast<int>(e.ss);
  p[10] = static_cast<char>(whole_s);
  p[11] = 0x07;                                               // validDate, validTime, fullyResolved
  put_le<uint32_t>(p, 12, round_u32(e.t_acc_ns));             // tAcc, ns
  put_le<int32_t>(p, 16, round_i32((e.ss - whole_s) * 1e9));  // nano
  p[20] = static_cast<char>(fix_type(e));
  p[21] = e.fix ? 0x01 : 0x00;  // gnssFixOK
  p[23] = static_cast<char>(e.fix ? e.num_sv : 0);
  put_le<int32_t>(p, 24, round_i32(e.lon_deg * 1e7));
  put_le<int32_t>(p, 28, round_i32(e.lat_deg * 1e7));
  put_le<int32_t>(p, 32, round_i32((e.alt_msl_m + e.geoid_sep_m) * 1e3));
  put_le<int32_t>(p, 36, round_i32(e.alt_msl_m * 1e3));
  put_le<uint32_t>(p, 40, round_u32((e.fix ? e.h_acc_m : 9999.0) * 1e3));  // hAcc, mm
  put_le<uint32_t>(p, 44, round_u32((e.fix ? e.v_acc_m : 9999.0) * 1e3));  // vAcc, mm
  put_le<int32_t>(p, 48, round_i32(e.vn_mps * 1e3));                       // mm/s
  put_le<int32_t>(p, 52, round_i32(e.ve_mps * 1e3));
  put_le<int32_t>(p, 56, round_i32(e.vd_mps * 1e3));
  put_le<int32_t>(p, 60, round_i32(e.speed_mps() * 1e3));
  put_le<int32_t>(p, 64, round_i32(e.course_deg() * 1e5));
  put_le<uint32_t>(p, 68, round_u32((e.fix ? e.s_acc_mps : 99.0) * 1e3));  // sAcc, mm/s
  // headAcc: the course's uncertainty, 180 degrees when standing still.
  const double head_acc = e.speed_mps() > e.s_acc_mps
                              ? std::min(180.0, std::atan2(e.s_acc_mps, e.speed_mps()) / kDeg)
                              : 180.0;
  put_le<uint32_t>(p, 72, round_u32(head_acc * 1e5));
  put_le<uint16_t>(p, 76, static_cast<uint16_t>(std::lround((e.fix ? kPdop : 99.99) * 100)));
  p[78] = e.fix ? 0 : 0x01;  // flags3: invalidLlh
  return p;
}

std::string nav_sol_payload(const Epoch& e) {
  std::string p(52, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  put_le<int16_t>(p, 8, static_cast<int16_t>(e.gps_ms / 604'800'000));  // GPS week
  p[10] = static_cast<char>(fix_type(e));
  p[11] = static_cast<char>(0x0C | (e.fix ? 0x01 : 0x00));  // gpsFixOK, WKNSET, TOWSET
  double x, y, z;
  std::vector<double> M(9);  // ENU -> ECEF at the position
  GeographicLib::Geocentric::WGS84().Forward(e.lat_deg, e.lon_deg, e.alt_msl_m + e.geoid_sep_m, x,
                                             y, z, M);
  const double v[3] = {e.ve_mps, e.vn_mps, -e.vd_mps};
  for (int r = 0; r < 3; ++r)
    put_le<int32_t>(p, 28 + 4 * static_cast<size_t>(r),
                    round_i32((M[3 * r] * v[0] + M[3 * r + 1] * v[1] + M[3 * r + 2] * v[2]) * 100));
  put_le<int32_t>(p, 12, round_i32(x * 100));  // cm
  put_le<int32_t>(p, 16, round_i32(y * 100));
  put_le<int32_t>(p, 20, round_i32(z * 100));
  put_le<uint32_t>(p, 24, round_u32(std::hypot(e.h_acc_m, e.v_acc_m) * 100));  // pAcc, cm
  put_le<uint32_t>(p, 40, round_u32(e.s_acc_mps * 100));                       // sAcc, cm/s
  put_le<uint16_t>(p, 44, static_cast<uint16_t>(std::lround((e.fix ? kPdop : 99.99) * 100)));
  p[47] = static_cast<char>(e.fix ? e.num_sv : 0);
  return p;
}

std::string nav_posllh_payload(const Epoch& e) {
  std::string p(28, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  put_le<int32_t>(p, 4, round_i32(e.lon_deg * 1e7));
  put_le<int32_t>(p, 8, round_i32(e.lat_deg * 1e7));
  put_le<int32_t>(p, 12, round_i32((e.alt_msl_m + e.geoid_sep_m) * 1e3));
  put_le<int32_t>(p, 16, round_i32(e.alt_msl_m * 1e3));
  put_le<uint32_t>(p, 20, round_u32((e.fix ? e.h_acc_m : 9999.0) * 1e3));
  put_le<uint32_t>(p, 24, round_u32((e.fix ? e.v_acc_m : 9999.0) * 1e3));
  return p;
}

std::string nav_status_payload(const Epoch& e) {
  std::string p(16, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  p[4] = static_cast<char>(fix_type(e));
  p[5] = static_cast<char>(0x0C | (e.fix ? 0x01 : 0x00));         // gpsFixOk, wknSet, towSet
  put_le<uint32_t>(p, 8, e.fix ? round_u32(e.ttff_s * 1e3) : 0);  // ttff, ms
  put_le<uint32_t>(p, 12, round_u32(e.since_start_s * 1e3));      // msss, ms
  return p;
}

std::string nav_dop_payload(const Epoch& e) {
  std::string p(18, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  const double dops[7] = {kGdop, kPdop, kTdop, kVdop, kHdop, kNdop, kEdop};
  for (size_t i = 0; i < 7; ++i)
    put_le<uint16_t>(p, 4 + 2 * i,
                     static_cast<uint16_t>(std::lround((e.fix ? dops[i] : 99.99) * 100)));
  return p;
}

std::string nav_timeutc_payload(const Epoch& e) {
  std::string p(20, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  put_le<uint32_t>(p, 4, round_u32(e.t_acc_ns));
  const int whole_s = static_cast<int>(e.ss);
  put_le<int32_t>(p, 8, round_i32((e.ss - whole_s) * 1e9));
  put_le<uint16_t>(p, 12, static_cast<uint16_t>(e.year));
  p[14] = static_cast<char>(e.month);
  p[15] = static_cast<char>(e.day);
  p[16] = static_cast<char>(e.hh);
  p[17] = static_cast<char>(e.mm);
  p[18] = static_cast<char>(whole_s);
  p[19] = 0x07;  // validTOW, validWKN, validUTC
  return p;
}

std::string nav_sat_payload(const Epoch& e) {
  const auto& sats = simulated_satellites();
  std::string p(8 + 12 * sats.size(), '\0');
  put_le<uint32_t>(p, 0, itow(e));
  p[4] = 1;  // version
  p[5] = static_cast<char>(sats.size());
  for (size_t i = 0; i < sats.size(); ++i) {
    const auto& s = sats[i];
    const size_t at = 8 + 12 * i;
    p[at] = static_cast<char>(s.gnss_id);
    p[at + 1] = static_cast<char>(s.sv_id);
    p[at + 2] = static_cast<char>(s.cno_dbhz);
    p[at + 3] = static_cast<char>(s.elev_deg);
    put_le<int16_t>(p, at + 4, static_cast<int16_t>(s.azim_deg));
    // qualityInd 7 (code and carrier locked) or 1 (searching), svUsed, health 1 (healthy),
    // orbitSource 1 (ephemeris), ephAvail.
    uint32_t flags = s.cno_dbhz > 0 ? 7u : 1u;
    if (s.used && e.fix) flags |= 1u << 3;
    flags |= 1u << 4;
    if (s.cno_dbhz > 0) flags |= (1u << 8) | (1u << 11);
    put_le<uint32_t>(p, at + 8, flags);
  }
  return p;
}

namespace {
// ECEF position (cm) and velocity (cm/s) of an epoch.
struct Ecef {
  int32_t x, y, z, vx, vy, vz;
};
Ecef ecef_of(const Epoch& e) {
  double x, y, z;
  std::vector<double> M(9);  // ENU -> ECEF at the position
  GeographicLib::Geocentric::WGS84().Forward(e.lat_deg, e.lon_deg, e.alt_msl_m + e.geoid_sep_m, x,
                                             y, z, M);
  const double v[3] = {e.ve_mps, e.vn_mps, -e.vd_mps};
  double ve[3];
  for (int r = 0; r < 3; ++r) ve[r] = M[3 * r] * v[0] + M[3 * r + 1] * v[1] + M[3 * r + 2] * v[2];
  return {round_i32(x * 100),     round_i32(y * 100),     round_i32(z * 100),
          round_i32(ve[0] * 100), round_i32(ve[1] * 100), round_i32(ve[2] * 100)};
}
}  // namespace

std::string nav_posecef_payload(const Epoch& e) {
  std::string p(20, '\0');
  const Ecef c = ecef_of(e);
  put_le<uint32_t>(p, 0, itow(e));
  put_le<int32_t>(p, 4, c.x);
  put_le<int32_t>(p, 8, c.y);
  put_le<int32_t>(p, 12, c.z);
  put_le<uint32_t>(p, 16, round_u32(std::hypot(e.h_acc_m, e.v_acc_m) * 100));  // pAcc, cm
  return p;
}

std::string nav_velecef_payload(const Epoch& e) {
  std::string p(20, '\0');
  const Ecef c = ecef_of(e);
  put_le<uint32_t>(p, 0, itow(e));
  put_le<int32_t>(p, 4, c.vx);
  put_le<int32_t>(p, 8, c.vy);
  put_le<int32_t>(p, 12, c.vz);
  put_le<uint32_t>(p, 16, round_u32(e.s_acc_mps * 100));  // sAcc, cm/s
  return p;
}

std::string nav_timegps_payload(const Epoch& e) {
  std::string p(16, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  put_le<int16_t>(p, 8, static_cast<int16_t>(e.gps_ms / 604'800'000));  // week
  p[10] = static_cast<char>(kGpsUtcLeapSeconds);
  p[11] = 0x07;  // towValid, weekValid, leapSValid
  put_le<uint32_t>(p, 12, round_u32(e.t_acc_ns));
  return p;
}

std::string nav_timels_payload(const Epoch& e) {
  std::string p(24, '\0');
  put_le<uint32_t>(p, 0, itow(e));
  p[8] = 2;  // srcOfCurrLs: GPS
  p[9] = static_cast<char>(kGpsUtcLeapSeconds);
  p[10] = 2;     // srcOfLsChange: GPS (none announced)
  p[23] = 0x03;  // validCurrLs, validTimeToLsEvent
  return p;
}

std::string nav_svinfo_payload(const Epoch& e) {
  const auto& sats = simulated_satellites();
  std::string p(8 + 12 * sats.size(), '\0');
  put_le<uint32_t>(p, 0, itow(e));
  p[4] = static_cast<char>(sats.size());
  p[5] = 4;  // globalFlags: chipGen u-blox 8
  for (size_t i = 0; i < sats.size(); ++i) {
    const auto& s = sats[i];
    const size_t at = 8 + 12 * i;
    p[at] = static_cast<char>(i);
    p[at + 1] = static_cast<char>(s.nmea_prn);
    // svUsed, orbitAvail, orbitEph; quality 7 (code and carrier locked) or 1 (searching).
    p[at + 2] = static_cast<char>((s.used && e.fix ? 0x01 : 0) | (s.cno_dbhz > 0 ? 0x0C : 0));
    p[at + 3] = static_cast<char>(s.cno_dbhz > 0 ? 7 : 1);
    p[at + 4] = static_cast<char>(s.cno_dbhz);
    p[at + 5] = static_cast<char>(s.elev_deg);
    put_le<int16_t>(p, at + 6, static_cast<int16_t>(s.azim_deg));
  }
  return p;
}

std::string nav_pvt_payload(const Site& site, double t_s) {
  return nav_pvt_payload(epoch_at(site, t_s));
}

std::string nav_sol_payload(const Site& site, double t_s) {
  return nav_sol_payload(epoch_at(site, t_s));
}

// ------------------------------------------------------------------------------- simulator

namespace {

constexpr uint16_t key(uint8_t cls, uint8_t id) {
  return static_cast<uint16_t>(cls << 8 | id);
}

// Times to first fix of a NEO-M8 (u-blox NEO-M8 data sheet, UBX-15031086: hot 1 s, cold 26 s;
// warm taken as cold less the almanac: 25 s) and its start-up before it speaks.
constexpr double kTtffHotS = 1.0, kTtffWarmS = 25.0, kTtffColdS = 26.0, kBootS = 0.5;

// A message the M8 firmware has (protocol 18): NMEA F0 00..0F and PUBX F1, and the NAV, RXM, MON
// and TIM classes. CFG-MSG turning one off is acknowledged whatever it is.
bool known(uint16_t k) {
  const uint8_t cls = static_cast<uint8_t>(k >> 8), id = static_cast<uint8_t>(k & 0xFF);
  return (cls == ubx::kClsNmea && id <= 0x0F) || cls == 0xF1 || cls == ubx::kClsNav ||
         cls == 0x02 || cls == ubx::kClsMon || cls == 0x0D;
}

// The messages the simulator sends at a CFG-MSG rate; turning on one it does not send is
// refused (NAK), never acknowledged and then left silent.
bool modelled(uint16_t k) {
  switch (k) {
    case key(ubx::kClsNav, ubx::kNavPosllh):
    case key(ubx::kClsNav, ubx::kNavStatus):
    case key(ubx::kClsNav, ubx::kNavDop):
    case key(ubx::kClsNav, ubx::kNavSol):
    case key(ubx::kClsNav, ubx::kNavPvt):
    case key(ubx::kClsNav, ubx::kNavTimeUtc):
    case key(ubx::kClsNav, ubx::kNavSat):
    case key(ubx::kClsNav, ubx::kNavEoe):
    case key(ubx::kClsNav, ubx::kNavPosecef):
    case key(ubx::kClsNav, ubx::kNavVelecef):
    case key(ubx::kClsNav, ubx::kNavTimeGps):
    case key(ubx::kClsNav, ubx::kNavTimeLs):
    case key(ubx::kClsNav, ubx::kNavSvinfo):
    case key(ubx::kClsNmea, ubx::kNmeaGga):
    case key(ubx::kClsNmea, ubx::kNmeaGll):
    case key(ubx::kClsNmea, ubx::kNmeaGsa):
    case key(ubx::kClsNmea, ubx::kNmeaGsv):
    case key(ubx::kClsNmea, ubx::kNmeaRmc):
    case key(ubx::kClsNmea, ubx::kNmeaVtg):
    case key(ubx::kClsNmea, ubx::kNmeaZda):
      return true;
    default:
      return false;
  }
}

bool baud_ok(uint32_t baud) {
  for (uint32_t b : {4800u, 9600u, 19200u, 38400u, 57600u, 115200u, 230400u, 460800u, 921600u})
    if (b == baud) return true;
  return false;
}

std::string gnss_default() {
  // CFG-GNSS of ROM 3.01 at power-up: GPS, SBAS, QZSS, GLONASS on; Galileo, BeiDou, IMES off.
  std::string p(4 + 8 * 7, '\0');
  p[1] = 32, p[2] = 32, p[3] = 7;  // numTrkChHw, numTrkChUse, numConfigBlocks
  const struct {
    uint8_t id, res, max;
    bool on;
  } blocks[7] = {{0, 8, 16, true}, {1, 1, 3, true}, {2, 4, 8, false}, {3, 8, 16, false},
                 {4, 0, 8, false}, {5, 0, 3, true}, {6, 8, 14, true}};
  for (size_t i = 0; i < 7; ++i) {
    const size_t at = 4 + 8 * i;
    p[at] = static_cast<char>(blocks[i].id);
    p[at + 1] = static_cast<char>(blocks[i].res);
    p[at + 2] = static_cast<char>(blocks[i].max);
    put_le<uint32_t>(p, at + 4, (blocks[i].on ? 1u : 0u) | 0x00010000u);  // sigCfgMask: L1
  }
  return p;
}

std::string nav5_default() {
  std::string p(36, '\0');
  put_le<uint16_t>(p, 0, 0xFFFF);  // mask (as polled: every field)
  p[2] = 0;                        // dynModel: portable
  p[3] = 3;                        // fixMode: auto 2D/3D
  put_le<uint32_t>(p, 8, 10000);   // fixedAltVar 1 m^2
  p[12] = 5;                       // minElev
  put_le<uint16_t>(p, 14, 250);    // pDop 25.0
  put_le<uint16_t>(p, 16, 250);    // tDop
  put_le<uint16_t>(p, 18, 100);    // pAcc 100 m
  put_le<uint16_t>(p, 20, 300);    // tAcc 300 m
  p[23] = 60;                      // dgnssTimeout
  return p;
}

std::string nmea_default() {
  std::string p(20, '\0');
  p[1] = 0x40;  // nmeaVersion 4.0
  p[15] = 1;    // version 1 of this message (protocol 18)
  return p;
}

}  // namespace

struct Simulator::Config {
  uint32_t baud = 9600;
  uint32_t mode = 0x000008D0;  // 8N1
  uint16_t in_proto = ubx::kProtoUbx | ubx::kProtoNmea | ubx::kProtoRtcm;
  uint16_t out_proto = ubx::kProtoUbx | ubx::kProtoNmea;
  uint16_t meas_rate_ms = 1000, nav_rate = 1, time_ref = 1;  // 1 Hz, GPS time
  std::map<uint16_t, uint8_t> rate;  // message -> every N epochs on UART1 (0: off)
  std::string nav5 = nav5_default(), gnss = gnss_default(), nmea = nmea_default();
  std::string inf_ubx = std::string(10, '\0'), inf_nmea = std::string(10, '\0');
  Config() {
    for (uint8_t id :
         {ubx::kNmeaGga, ubx::kNmeaGll, ubx::kNmeaGsa, ubx::kNmeaGsv, ubx::kNmeaRmc, ubx::kNmeaVtg})
      rate[key(ubx::kClsNmea, id)] = 1;
    inf_nmea[0] = 1;         // protocolID NMEA
    inf_nmea[4 + 1] = 0x07;  // UART1: errors, warnings, notices as $GxTXT
  }
  uint8_t rate_of(uint16_t k) const {
    const auto it = rate.find(k);
    return it == rate.end() ? 0 : it->second;
  }
};

struct Simulator::Impl {
  Simulator& sim;
  Site site;
  ReceiverIdentity id;
  std::mt19937_64 rng;
  Config cur, saved;
  std::unique_ptr<core::UartTx> tx;
  std::vector<uint8_t> ubx_in;
  std::string nmea_in;
  double started_s = 0;      // power-up or the last restart
  double fix_from_s = -1e9;  // when the current fix was (or will be) acquired
  bool gnss_stopped = false;
  uint64_t epoch_index = 0;
  double last_epoch_t_s = -1;
  Epoch last;  // the last epoch's solution: what polls between epochs answer
  // The error model's state (metres, m/s) and when it was last advanced.
  double err_e = 0, err_n = 0, err_u = 0, err_t_s = 0;
  bool err_init = false;

  Impl(Simulator& s, Site st, uint64_t seed, ReceiverIdentity ident)
      : sim(s), site(std::move(st)), id(std::move(ident)), rng(seed) {}

  void send(const std::string& bytes, double t_s) { tx->send(bytes, t_s); }
  void send_ubx(uint8_t cls, uint8_t msg, const std::string& payload, double t_s) {
    if (cur.out_proto & ubx::kProtoUbx) send(ubx::frame(cls, msg, payload), t_s);
  }
  void send_nmea(const std::string& sentences, double t_s) {
    if (cur.out_proto & ubx::kProtoNmea) send(sentences, t_s);
  }
  void ack(uint8_t cls, uint8_t msg, bool ok, double t_s) {
    // ACK/NAK are UBX: sent whatever outProtoMask says (the u-blox manual: always on the port
    // the message came in on).
    send(ubx::frame(ubx::kClsAck, ok ? ubx::kAckAck : ubx::kAckNak,
                    std::string{static_cast<char>(cls), static_cast<char>(msg)}),
         t_s);
  }

  void banner(double t_s) {
    std::string out = nmea::sentence("GPTXT,01,01,02,u-blox ag - www.u-blox.com");
    out += nmea::sentence("GPTXT,01,01,02,HW UBX-M8030 " + id.hardware);
    out += nmea::sentence("GPTXT,01,01,02," + id.software);
    for (const auto& x : id.extensions) out += nmea::sentence("GPTXT,01,01,02," + x);
    out += nmea::sentence("GPTXT,01,01,02,ANTSUPERV=AC SD PDoS SR");
    out += nmea::sentence("GPTXT,01,01,02,ANTSTATUS=OK");
    send_nmea(out, t_s);
  }

  // A restart: the saved configuration (the port's rate too), a boot, the banner, no fix until
  // ttff_s has passed.
  void restart(double t_s, double ttff_s, bool reload) {
    if (reload) {
      const uint32_t old = cur.baud;
      cur = saved;
      if (cur.baud != old) tx->change_baud(static_cast<int>(cur.baud));
    }
    started_s = t_s;
    fix_from_s = t_s + ttff_s;
    epoch_index = 0;
    banner(t_s + kBootS);
    sim.restarts_.fetch_add(1);
  }

  double period_s() const { return cur.meas_rate_ms / 1000.0; }

  // The next epoch after t_s on the measurement grid of UTC (a 1 Hz receiver computes at whole
  // seconds).
  double next_epoch_after(double t_s) const {
    const double p = period_s();
    const double utc = site.start_utc_s + t_s;
    const double k = std::floor(utc / p + 1e-9) + 1;
    return k * p - site.start_utc_s;
  }

  void advance_errors(double t_s) {
    const auto& er = site.errors;
    std::normal_distribution<double> unit(0.0, 1.0);
    const double sh = er.h_sigma_m / std::sqrt(2.0), sv = er.v_sigma_m;
    if (!err_init) {
      err_e = sh * unit(rng), err_n = sh * unit(rng), err_u = sv * unit(rng);
      err_init = true;
    } else {
      const double a = std::exp(-(t_s - err_t_s) / er.tau_s);
      const double b = std::sqrt(std::max(0.0, 1 - a * a));
      err_e = a * err_e + b * sh * unit(rng);
      err_n = a * err_n + b * sh * unit(rng);
      err_u = a * err_u + b * sv * unit(rng);
    }
    err_t_s = t_s;
  }

  Epoch solve(double t_s) {
    Epoch e = epoch_at(site, t_s);
    advance_errors(t_s);
    const GeographicLib::LocalCartesian enu(e.lat_deg, e.lon_deg, e.alt_msl_m + e.geoid_sep_m);
    double lat, lon, h;
    enu.Reverse(err_e, err_n, err_u, lat, lon, h);
    e.lat_deg = lat, e.lon_deg = lon, e.alt_msl_m = h - e.geoid_sep_m;
    std::normal_distribution<double> unit(0.0, 1.0);
    const double sv = site.errors.speed_sigma_mps / std::sqrt(3.0);
    e.vn_mps += sv * unit(rng), e.ve_mps += sv * unit(rng), e.vd_mps += sv * unit(rng);
    e.fix = !gnss_stopped && t_s >= fix_from_s;
    e.ttff_s = std::max(0.0, fix_from_s - started_s);
    e.since_start_s = t_s - started_s;
    if (!e.fix) e.num_sv = 0;
    return e;
  }

  void epoch(double t_s) {
    last = solve(t_s);
    last_epoch_t_s = t_s;
    const Epoch& e = last;
    auto due = [&](uint8_t cls, uint8_t msg) {
      const uint8_t r = cur.rate_of(key(cls, msg));
      return r != 0 && epoch_index % r == 0;
    };
    // NMEA in a u-blox M8's order, each sentence on the line on its own (a whole sentence is lost
    // when the buffer is full, never a part of one).
    if (cur.out_proto & ubx::kProtoNmea) {
      const struct {
        uint8_t msg;
        bool NmeaSet::*field;
      } order[] = {{ubx::kNmeaRmc, &NmeaSet::rmc}, {ubx::kNmeaVtg, &NmeaSet::vtg},
                   {ubx::kNmeaGga, &NmeaSet::gga}, {ubx::kNmeaGsa, &NmeaSet::gsa},
                   {ubx::kNmeaGsv, &NmeaSet::gsv}, {ubx::kNmeaGll, &NmeaSet::gll},
                   {ubx::kNmeaZda, &NmeaSet::zda}};
      for (const auto& o : order) {
        if (!due(ubx::kClsNmea, o.msg)) continue;
        NmeaSet only{false, false, false, false, false, false, false};
        only.*(o.field) = true;
        send(nmea_epoch(e, only), t_s);
      }
    }
    if (cur.out_proto & ubx::kProtoUbx) {
      const struct {
        uint8_t msg;
        std::string (*payload)(const Epoch&);
      } order[] = {
          {ubx::kNavPosecef, &nav_posecef_payload}, {ubx::kNavPosllh, &nav_posllh_payload},
          {ubx::kNavStatus, &nav_status_payload},   {ubx::kNavDop, &nav_dop_payload},
          {ubx::kNavSol, &nav_sol_payload},         {ubx::kNavPvt, &nav_pvt_payload},
          {ubx::kNavVelecef, &nav_velecef_payload}, {ubx::kNavTimeGps, &nav_timegps_payload},
          {ubx::kNavTimeUtc, &nav_timeutc_payload}, {ubx::kNavTimeLs, &nav_timels_payload},
          {ubx::kNavSvinfo, &nav_svinfo_payload},   {ubx::kNavSat, &nav_sat_payload}};
      bool any = false;
      for (const auto& o : order)
        if (due(ubx::kClsNav, o.msg)) {
          send(ubx::frame(ubx::kClsNav, o.msg, o.payload(e)), t_s);
          any = true;
        }
      if (any && due(ubx::kClsNav, ubx::kNavEoe)) {
        std::string p(4, '\0');
        put_le<uint32_t>(p, 0, itow(e));
        send(ubx::frame(ubx::kClsNav, ubx::kNavEoe, p), t_s);
      }
    }
    ++epoch_index;
  }

  std::string port_payload() const {
    std::string p(20, '\0');
    p[0] = ubx::kPortUart1;
    put_le<uint32_t>(p, 4, cur.mode);
    put_le<uint32_t>(p, 8, cur.baud);
    put_le<uint16_t>(p, 12, cur.in_proto);
    put_le<uint16_t>(p, 14, cur.out_proto);
    return p;
  }

  std::string mon_ver() const {
    std::string p(40 + 30 * id.extensions.size(), '\0');
    std::memcpy(p.data(), id.software.data(), std::min<size_t>(29, id.software.size()));
    std::memcpy(p.data() + 30, id.hardware.data(), std::min<size_t>(9, id.hardware.size()));
    for (size_t i = 0; i < id.extensions.size(); ++i)
      std::memcpy(p.data() + 40 + 30 * i, id.extensions[i].data(),
                  std::min<size_t>(29, id.extensions[i].size()));
    return p;
  }

  static std::string mon_hw() {
    std::string p(60, '\0');
    put_le<uint16_t>(p, 16, 87);    // noisePerMS
    put_le<uint16_t>(p, 18, 5120);  // agcCnt
    p[20] = 2;                      // aStatus: OK
    p[21] = 1;                      // aPower: on
    p[22] = 0x01;                   // flags: RTC calibrated
    p[45] = 12;                     // jamInd
    return p;
  }

  // A NAV message polled with an empty payload: the last epoch's solution.
  bool poll_nav(uint8_t msg, double t_s) {
    if (last_epoch_t_s < 0) last = solve(clock_now()), last_epoch_t_s = clock_now();
    const Epoch& e = last;
    std::string p;
    switch (msg) {
      case ubx::kNavPvt:
        p = nav_pvt_payload(e);
        break;
      case ubx::kNavSol:
        p = nav_sol_payload(e);
        break;
      case ubx::kNavPosllh:
        p = nav_posllh_payload(e);
        break;
      case ubx::kNavStatus:
        p = nav_status_payload(e);
        break;
      case ubx::kNavDop:
        p = nav_dop_payload(e);
        break;
      case ubx::kNavTimeUtc:
        p = nav_timeutc_payload(e);
        break;
      case ubx::kNavSat:
        p = nav_sat_payload(e);
        break;
      case ubx::kNavPosecef:
        p = nav_posecef_payload(e);
        break;
      case ubx::kNavVelecef:
        p = nav_velecef_payload(e);
        break;
      case ubx::kNavTimeGps:
        p = nav_timegps_payload(e);
        break;
      case ubx::kNavTimeLs:
        p = nav_timels_payload(e);
        break;
      case ubx::kNavSvinfo:
        p = nav_svinfo_payload(e);
        break;
      default:
        return false;
    }
    send_ubx(ubx::kClsNav, msg, p, t_s);
    return true;
  }

  double clock_now() const { return sim.clock_.now_s(); }

  void cfg(uint8_t msg, const std::vector<uint8_t>& p, double t_s) {
    const size_t len = p.size();
    auto answer = [&](const std::string& payload) {
      send_ubx(ubx::kClsCfg, msg, payload, t_s);
      ack(ubx::kClsCfg, msg, true, t_s);
    };
    switch (msg) {
      case ubx::kCfgPrt:
        if (len == 0 || (len == 1 && p[0] == ubx::kPortUart1)) return answer(port_payload());
        if (len == 1) return ack(ubx::kClsCfg, msg, false, t_s);  // a port it does not have
        if (len == 20 && p[0] == ubx::kPortUart1 && baud_ok(get_le<uint32_t>(p, 8))) {
          cur.mode = get_le<uint32_t>(p, 4);
          cur.in_proto = get_le<uint16_t>(p, 12);
          cur.out_proto = get_le<uint16_t>(p, 14);
          const uint32_t baud = get_le<uint32_t>(p, 8);
          // The port is reconfigured: what waited in its buffer is gone; the ACK goes at the old
          // rate, then the new one.
          if (baud != cur.baud) tx->drop_unsent();
          ack(ubx::kClsCfg, msg, true, t_s);
          if (baud != cur.baud) tx->change_baud(static_cast<int>(baud));
          cur.baud = baud;
          return;
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgMsg: {
        if (len == 2) {  // poll: the rate on each of the six ports
          std::string r(8, '\0');
          r[0] = static_cast<char>(p[0]), r[1] = static_cast<char>(p[1]);
          r[2 + ubx::kPortUart1] = static_cast<char>(cur.rate_of(key(p[0], p[1])));
          return answer(r);
        }
        if (len == 3 || len == 8) {
          const uint16_t k = key(p[0], p[1]);
          const uint8_t rate = len == 3 ? p[2] : p[2 + ubx::kPortUart1];
          if (modelled(k) || (rate == 0 && known(k))) {
            cur.rate[k] = rate;
            return ack(ubx::kClsCfg, msg, true, t_s);
          }
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      }
      case ubx::kCfgRate:
        if (len == 0)
          return answer(std::string{
              static_cast<char>(cur.meas_rate_ms & 0xFF), static_cast<char>(cur.meas_rate_ms >> 8),
              static_cast<char>(cur.nav_rate & 0xFF), static_cast<char>(cur.nav_rate >> 8),
              static_cast<char>(cur.time_ref & 0xFF), static_cast<char>(cur.time_ref >> 8)});
        if (len == 6) {
          const uint16_t ms = get_le<uint16_t>(p, 0), nav = get_le<uint16_t>(p, 2);
          if (ms >= 100 && ms <= 10000 && nav >= 1 && get_le<uint16_t>(p, 4) <= 1) {
            cur.meas_rate_ms = ms, cur.nav_rate = nav, cur.time_ref = get_le<uint16_t>(p, 4);
            return ack(ubx::kClsCfg, msg, true, t_s);
          }
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgNav5:
        if (len == 0) return answer(cur.nav5);
        if (len == 36) {
          const std::string keep_mask = cur.nav5.substr(0, 2);
          cur.nav5.assign(p.begin(), p.end());
          cur.nav5.replace(0, 2, keep_mask);
          return ack(ubx::kClsCfg, msg, true, t_s);
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgGnss:
        if (len == 0) return answer(cur.gnss);
        if (len >= 4 && len == 4 + 8 * static_cast<size_t>(p[3])) {
          cur.gnss.assign(p.begin(), p.end());
          return ack(ubx::kClsCfg, msg, true, t_s);
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgNmea:
        if (len == 0) return answer(cur.nmea);
        if (len == 4 || len == 12 || len == 20) {
          cur.nmea.replace(0, len, std::string(p.begin(), p.end()));
          return ack(ubx::kClsCfg, msg, true, t_s);
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgInf:
        if (len == 1 && p[0] <= 1) {  // poll one protocol's INF messages
          send_ubx(ubx::kClsCfg, msg, p[0] == 0 ? cur.inf_ubx : cur.inf_nmea, t_s);
          return ack(ubx::kClsCfg, msg, true, t_s);
        }
        if (len > 0 && len % 10 == 0) {
          for (size_t at = 0; at < len; at += 10)
            if (p[at] <= 1)
              (p[at] == 0 ? cur.inf_ubx : cur.inf_nmea)
                  .assign(p.begin() + static_cast<long>(at),
                          p.begin() + static_cast<long>(at + 10));
          return ack(ubx::kClsCfg, msg, true, t_s);
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgCfg:
        if (len == 12 || len == 13) {
          const uint32_t clear = get_le<uint32_t>(p, 0), save = get_le<uint32_t>(p, 4),
                         load = get_le<uint32_t>(p, 8);
          // Every section at once (ioPort, msgConf, infMsg, navConf, rxmConf, ...).
          if (clear) saved = Config{};
          if (save) saved = cur;
          ack(ubx::kClsCfg, msg, true, t_s);
          if (load) {
            const uint32_t old = cur.baud;
            cur = saved;
            if (cur.baud != old) tx->change_baud(static_cast<int>(cur.baud));
          }
          return;
        }
        return ack(ubx::kClsCfg, msg, false, t_s);
      case ubx::kCfgRst:
        if (len == 4) {  // no ACK: the receiver restarts
          const uint16_t bbr = get_le<uint16_t>(p, 0);
          const uint8_t mode = p[2];
          const double ttff = bbr == 0 ? kTtffHotS : bbr == 0x0001 ? kTtffWarmS : kTtffColdS;
          if (mode == 0x08) {  // GNSS stop: no fix until started again
            gnss_stopped = true;
          } else if (mode == 0x09) {
            gnss_stopped = false;
            fix_from_s = t_s + kTtffHotS;
          } else if (mode == 0x02) {  // GNSS only: the configuration stays
            fix_from_s = t_s + ttff;
          } else {  // 0x00, 0x01, 0x04: the whole receiver
            restart(t_s, ttff, true);
          }
        }
        return;
      default:
        return ack(ubx::kClsCfg, msg, false, t_s);
    }
  }

  void ubx_message(uint8_t cls, uint8_t msg, const std::vector<uint8_t>& p, double t_s) {
    if (cls == ubx::kClsCfg) return cfg(msg, p, t_s);
    if (!p.empty()) return;  // only polls of the other classes are answered
    if (cls == ubx::kClsMon && msg == ubx::kMonVer) return send_ubx(cls, msg, mon_ver(), t_s);
    if (cls == ubx::kClsMon && msg == ubx::kMonHw) return send_ubx(cls, msg, mon_hw(), t_s);
    if (cls == ubx::kClsNav) poll_nav(msg, t_s);
  }

  void nmea_line(const std::string& s, double t_s) {
    // "$PUBX,00*33": a poll, checksum checked; everything else in NMEA is ignored here.
    const size_t star = s.find('*');
    if (s.size() < 2 || s[0] != '$' || star == std::string::npos || star + 3 > s.size()) return;
    const std::string body = s.substr(1, star - 1);
    if (std::strtoul(s.substr(star + 1, 2).c_str(), nullptr, 16) != nmea::checksum(body)) return;
    if (body == "PUBX,00" || body == "PUBX,04") {
      if (last_epoch_t_s < 0) last = solve(t_s), last_epoch_t_s = t_s;
      send_nmea(body == "PUBX,00" ? pubx_position(last) : pubx_time(last), t_s);
    }
  }

  void input(const uint8_t* b, size_t n, double t_s) {
    for (size_t i = 0; i < n; ++i) {
      if (!ubx_in.empty() || b[i] == 0xB5) {
        ubx_in.push_back(b[i]);
        if (ubx_in.size() == 2 && ubx_in[1] != 0x62) ubx_in.clear();
        if (ubx_in.size() >= 6) {
          const size_t len = ubx_in[4] | (ubx_in[5] << 8);
          if (len > 1024) {  // no input message is this long: a false sync
            ubx_in.clear();
          } else if (ubx_in.size() == 8 + len) {
            uint8_t ca = 0, cb = 0;
            for (size_t k = 2; k < 6 + len; ++k)
              ca = static_cast<uint8_t>(ca + ubx_in[k]), cb = static_cast<uint8_t>(cb + ca);
            // A bad checksum is ignored, as the receiver does.
            if (ca == ubx_in[6 + len] && cb == ubx_in[7 + len] && (cur.in_proto & ubx::kProtoUbx))
              ubx_message(ubx_in[2], ubx_in[3],
                          std::vector<uint8_t>(ubx_in.begin() + 6,
                                               ubx_in.begin() + 6 + static_cast<long>(len)),
                          t_s);
            ubx_in.clear();
          }
        }
        continue;
      }
      const char c = static_cast<char>(b[i]);
      if (c == '$') nmea_in.clear();
      if (c == '\r' || c == '\n') {
        if (!nmea_in.empty() && (cur.in_proto & ubx::kProtoNmea)) nmea_line(nmea_in, t_s);
        nmea_in.clear();
      } else if (nmea_in.size() < 128 && (!nmea_in.empty() || c == '$')) {
        nmea_in += c;
      }
    }
  }
};

Simulator::Simulator(core::Clock& clock, Site site, int rate_hz, uint64_t seed, ReceiverIdentity id)
    : impl_(std::make_unique<Impl>(*this, std::move(site), seed, std::move(id))),
      pty_(&clock, 9600),
      clock_(clock) {
  Impl& m = *impl_;
  if (rate_hz >= 1 && rate_hz <= 10) m.cur.meas_rate_ms = static_cast<uint16_t>(1000 / rate_hz);
  m.saved = m.cur;
  m.tx = std::make_unique<core::UartTx>(clock, "bn250 uart", static_cast<int>(m.cur.baud), 4096,
                                        [this](const std::string& b, int baud, double, int) {
                                          if (running_ && !dead_)
                                            pty_.write_all(pty_.as_received(b, baud), running_);
                                        });
}

Simulator::~Simulator() {
  stop();
}

int Simulator::baud() const {
  return impl_->tx->baud();
}

uint64_t Simulator::bytes_lost_to_line() const {
  return impl_->tx->dropped_bytes();
}

void Simulator::start() {
  running_ = true;
  thread_ = core::Thread(clock_, "bn250 simulator", [this] { run(); });
}

void Simulator::stop() {
  running_ = false;
  thread_.join();
  if (impl_ && impl_->tx) impl_->tx->stop();
}

void Simulator::run() {
  Impl& m = *impl_;
  const double t0 = clock_.now_s();
  m.started_s = t0;
  m.banner(t0);  // heard only by whoever has the port open at power-up
  double t_next = m.next_epoch_after(t0 - 1e-9);
  uint8_t buf[256];
  while (running_) {
    const size_t n = pty_.wait_read(clock_, buf, sizeof buf, t_next);
    const double now = clock_.now_s();
    // What a port at another rate sends is noise to the receiver's UART: nothing it reads.
    if (n > 0 && !dead_ && (pty_.line_baud() == m.tx->baud() || pty_.line_baud() == 0))
      m.input(buf, n, now);
    if (now >= t_next) {
      if (!dead_) m.epoch(t_next);
      t_next = m.next_epoch_after(t_next);
    } else if (n > 0) {
      // A new rate moves the next epoch onto its own grid.
      t_next = std::min(t_next, m.next_epoch_after(now));
    }
  }
}

}  // namespace hilbench::sensors::bn250
