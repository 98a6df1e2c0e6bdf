#include "hilbench/sensors/ubx.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <type_traits>

#include <GeographicLib/Geocentric.hpp>

#include "gnss_time.hpp"

namespace hilbench::sensors::ubx {

std::string frame(uint8_t cls, uint8_t id, const std::string& payload) {
  std::string f = {'\xB5',
                   '\x62',
                   static_cast<char>(cls),
                   static_cast<char>(id),
                   static_cast<char>(payload.size() & 0xFF),
                   static_cast<char>(payload.size() >> 8)};
  f += payload;
  uint8_t a = 0, b = 0;
  for (size_t i = 2; i < f.size(); ++i)
    a = static_cast<uint8_t>(a + static_cast<uint8_t>(f[i])), b = static_cast<uint8_t>(b + a);
  f += static_cast<char>(a);
  f += static_cast<char>(b);
  return f;
}

namespace {
using gnss_time::civil_date;
using gnss_time::hms;
using gnss_time::kGpsEpochDays;
using gnss_time::kGpsUtcLeapSeconds;

// A checksum proves the bytes arrived, not that they make sense: no angle beyond its range.
double checked_angle(double deg, double max_deg) {
  return std::abs(deg) <= max_deg ? deg : std::nan("");
}

template <typename T>
T le(const std::vector<uint8_t>& p, size_t at) {  // little-endian field of a UBX payload
  uint64_t v = 0;
  for (size_t i = 0; i < sizeof(T); ++i) v |= static_cast<uint64_t>(p[at + i]) << (8 * i);
  return static_cast<T>(static_cast<std::make_unsigned_t<T>>(v));
}
}  // namespace

void StreamParser::feed(const uint8_t* data, size_t n, double t_s, std::vector<GnssFix>& out) {
  for (size_t i = 0; i < n; ++i) {
    const uint8_t c = data[i];
    if (buf_.empty()) {
      if (sync1_) {
        sync1_ = false;
        if (c == 0x62) {
          buf_ = {0xB5, 0x62};
          continue;
        }
        const uint8_t b5 = 0xB5;  // not a frame after all: both bytes belong to the text stream
        nmea_.feed(&b5, 1, t_s, out);
      }
      if (c == 0xB5) {
        sync1_ = true;
        continue;
      }
      // Text up to the next possible UBX sync goes to the NMEA reader in one piece.
      const auto* next = static_cast<const uint8_t*>(std::memchr(data + i, 0xB5, n - i));
      const size_t run = next ? static_cast<size_t>(next - (data + i)) : n - i;
      nmea_.feed(data + i, run, t_s, out);
      i += run - 1;
      continue;
    }
    buf_.push_back(c);
    if (buf_.size() == 6) {
      const size_t len = buf_[4] | (buf_[5] << 8);
      if (len > kMaxPayload) {  // a false sync in garbage: drop it and go on
        ++ubx_.too_long;
        buf_.clear();
        continue;
      }
    }
    if (buf_.size() < 8) continue;
    const size_t len = buf_[4] | (buf_[5] << 8);
    if (buf_.size() < 8 + len) continue;
    uint8_t a = 0, b = 0;
    for (size_t k = 2; k < 6 + len; ++k)
      a = static_cast<uint8_t>(a + buf_[k]), b = static_cast<uint8_t>(b + a);
    if (a == buf_[6 + len] && b == buf_[7 + len]) {
      ++ubx_.frames;
      frame(buf_[2], buf_[3],
            std::vector<uint8_t>(buf_.begin() + 6, buf_.begin() + 6 + static_cast<long>(len)), t_s,
            out);
      buf_.clear();
    } else {
      // Not a frame after all (a frame cut short whose length swallowed what came next, or a false
      // sync): everything after its first byte is read again, so a frame inside it is found.
      ++ubx_.bad_checksum;
      const std::vector<uint8_t> again(buf_.begin() + 1, buf_.end());
      buf_.clear();
      feed(again.data(), again.size(), t_s, out);
    }
  }
}

void StreamParser::frame(uint8_t cls, uint8_t id, const std::vector<uint8_t>& p, double t_s,
                         std::vector<GnssFix>& out) {
  if (cls == kClsNav && id == kNavPvt && p.size() >= 92) {
    ++ubx_.nav_pvt;
    GnssFix f;
    f.t_s = t_s;
    char b[40];
    const int nano = le<int32_t>(p, 16);
    // UTC from the date/time fields; nano may be negative (the second not yet complete).
    double sec = p[10] + nano * 1e-9;
    // Only a date and time the receiver marks valid (validDate, validTime) and that exist.
    const bool time_ok = (p[11] & 0x03) == 0x03 && p[6] >= 1 && p[6] <= 12 && p[7] >= 1 &&
                         p[7] <= 31 && p[8] < 24 && p[9] < 60 && p[10] <= 60 &&
                         std::abs(nano) <= 1'000'000'000;
    if (time_ok) {
      std::snprintf(b, sizeof b, "%04u-%02u-%02uT%02u:%02u:%05.2fZ", le<uint16_t>(p, 4), p[6], p[7],
                    p[8], p[9], sec);
      f.time_utc = b;
    }
    const uint8_t fix_type = p[20];
    const bool ok = (p[21] & 0x01) != 0;  // gnssFixOK
    f.fix_quality = ok && fix_type >= 2 && fix_type <= 4 ? 1 : 0;
    f.fix_type = fix_type == 2 ? 2 : (fix_type == 3 || fix_type == 4) ? 3 : 1;
    f.num_sats = p[23];
    f.lon_deg = checked_angle(le<int32_t>(p, 24) * 1e-7, 180.0);
    f.lat_deg = checked_angle(le<int32_t>(p, 28) * 1e-7, 90.0);
    f.alt_hae_direct_m = le<int32_t>(p, 32) * 1e-3;
    f.alt_msl_m = le<int32_t>(p, 36) * 1e-3;
    f.geoid_sep_m = f.alt_hae_direct_m - f.alt_msl_m;
    f.vn_mps = le<int32_t>(p, 48) * 1e-3;
    f.ve_mps = le<int32_t>(p, 52) * 1e-3;
    f.vd_mps = le<int32_t>(p, 56) * 1e-3;
    f.speed_mps = le<int32_t>(p, 60) * 1e-3;
    f.course_deg = le<int32_t>(p, 64) * 1e-5;
    f.pdop = le<uint16_t>(p, 76) * 0.01;
    out.push_back(f);
  } else if (cls == kClsNav && id == kNavPosllh &&
             p.size() >= 28) {  // NAV-POSLLH: a position, no time or fix type
    ++ubx_.nav_posllh;
    GnssFix f;
    f.t_s = t_s;
    f.lon_deg = checked_angle(le<int32_t>(p, 4) * 1e-7, 180.0);
    f.lat_deg = checked_angle(le<int32_t>(p, 8) * 1e-7, 90.0);
    f.alt_hae_direct_m = le<int32_t>(p, 12) * 1e-3;
    f.alt_msl_m = le<int32_t>(p, 16) * 1e-3;
    f.fix_quality = 1;
    out.push_back(f);
  } else if (cls == kClsNav && id == kNavSol && p.size() >= 52) {  // ECEF, GPS time
    ++ubx_.nav_sol;
    GnssFix f;
    f.t_s = t_s;
    const bool ok = (p[11] & 0x01) != 0;  // gpsFixOK
    const uint8_t fix_type = p[10];
    f.fix_quality = ok && fix_type >= 2 && fix_type <= 4 ? 1 : 0;
    f.fix_type = fix_type == 2 ? 2 : (fix_type == 3 || fix_type == 4) ? 3 : 1;
    const double x = le<int32_t>(p, 12) * 0.01, y = le<int32_t>(p, 16) * 0.01,
                 z = le<int32_t>(p, 20) * 0.01;
    double lat, lon, h;
    std::vector<double> M(9);
    GeographicLib::Geocentric::WGS84().Reverse(x, y, z, lat, lon, h, M);
    f.lat_deg = lat;
    f.lon_deg = lon;
    f.alt_hae_direct_m = h;
    // Velocity: ECEF -> local east, north, up with the rotation Reverse gives (M maps ENU to ECEF).
    const double vx = le<int32_t>(p, 28) * 0.01, vy = le<int32_t>(p, 32) * 0.01,
                 vz = le<int32_t>(p, 36) * 0.01;
    const double ve = M[0] * vx + M[3] * vy + M[6] * vz, vn = M[1] * vx + M[4] * vy + M[7] * vz,
                 vu = M[2] * vx + M[5] * vy + M[8] * vz;
    f.vn_mps = vn, f.ve_mps = ve, f.vd_mps = -vu;
    f.speed_mps = std::hypot(vn, ve);
    f.pdop = le<uint16_t>(p, 44) * 0.01;
    f.num_sats = p[47];
    if (p[11] & 0x0C) {  // week and time of week valid: UTC = GPS - leap seconds
      const int64_t gps_ms = static_cast<int64_t>(le<int16_t>(p, 8)) * 604'800'000 +
                             le<uint32_t>(p, 0) - kGpsUtcLeapSeconds * 1000;
      const int64_t days = gps_ms / 86'400'000 + kGpsEpochDays;
      const double tod = static_cast<double>(gps_ms % 86'400'000) / 1000.0;
      f.time_utc = civil_date(days) + "T" + hms(tod) + "Z";
    }
    out.push_back(f);
  } else if (cls == kClsCfg && id == kCfgPrt && p.size() >= 20) {  // a poll's answer
    ++ubx_.other;
    last_port_ = {p[0], le<uint32_t>(p, 8), last_port_.seq + 1};
  } else if (cls == kClsMon && id == kMonVer && p.size() >= 40 && (p.size() - 40) % 30 == 0) {
    ++ubx_.other;
    auto text = [&](size_t at, size_t n) {
      std::string t(reinterpret_cast<const char*>(p.data()) + at, n);
      t.resize(std::strlen(t.c_str()));
      return t;
    };
    Version v{text(0, 30), text(30, 10), {}, last_version_.seq + 1};
    for (size_t at = 40; at + 30 <= p.size(); at += 30) v.extensions.push_back(text(at, 30));
    last_version_ = std::move(v);
  } else if (cls == kClsAck && (id == kAckAck || id == kAckNak) && p.size() >= 2) {
    ++(id == kAckAck ? ubx_.ack : ubx_.nak);
    last_ack_ = {p[0], p[1], id == kAckAck, last_ack_.seq + 1};
  } else {
    ++ubx_.other;
  }
}

}  // namespace hilbench::sensors::ubx
