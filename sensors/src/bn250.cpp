#include "hilbench/sensors/bn250.hpp"

#include <unistd.h>

#if defined(__SSE2__) && !defined(HILBENCH_FORCE_SWAR)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <sstream>

#include <GeographicLib/Geocentric.hpp>
#include <GeographicLib/LocalCartesian.hpp>

#include "gnss_time.hpp"

namespace hilbench::sensors::bn250 {

uint8_t nmea_checksum(const std::string& body) {
  uint8_t c = 0;
  for (char ch : body) c ^= static_cast<uint8_t>(ch);
  return c;
}

std::string nmea_sentence(const std::string& body) {
  char tail[8];
  std::snprintf(tail, sizeof tail, "*%02X\r\n", nmea_checksum(body));
  return "$" + body + tail;
}

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Exact powers of ten: a double holds 10^k exactly up to k = 22.
constexpr std::array<double, 23> kPow10 = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                           1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                           1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

// A decimal field ("3959.4360", "-9.6", "0.004") as a double; NaN when empty or not a number. With
// at most 15 significant digits the digits and the power of ten are both exact doubles, so one
// division gives the correctly rounded value, as strtod would (Clinger's fast path); anything else
// (more digits, an exponent) goes to from_chars.
double num(std::string_view s) {
  const char* p = s.data();
  const char* const end = p + s.size();
  const bool neg = p < end && *p == '-';
  p += neg;
  auto digit = [](char c) { return static_cast<unsigned>(c - '0'); };
  uint64_t digits = 0;
  const char* const int_start = p;
  for (; p < end && digit(*p) < 10; ++p) digits = digits * 10 + digit(*p);
  ptrdiff_t n_digits = p - int_start, n_frac = 0;
  if (p < end && *p == '.') {
    const char* const frac_start = ++p;
    for (; p < end && digit(*p) < 10; ++p) digits = digits * 10 + digit(*p);
    n_frac = p - frac_start;
    n_digits += n_frac;
  }
  if (p == end && n_digits > 0 && n_digits <= 15) {
    const double v = static_cast<double>(digits) / kPow10[static_cast<size_t>(n_frac)];
    return neg ? -v : v;
  }
  if (n_digits <= 15 && (p == end || (*p != 'e' && *p != 'E'))) return kNaN;
  double v = 0;
  const auto r = std::from_chars(s.data(), end, v);
  return (r.ec == std::errc() && r.ptr == end) ? v : kNaN;
}

// A count field ("06"): its leading digits, 0 when none (as atoi).
int count(std::string_view s) {
  int v = 0;
  for (char c : s) {
    const auto d = static_cast<unsigned>(c - '0');
    if (d >= 10 || v > 100'000'000) break;
    v = v * 10 + static_cast<int>(d);
  }
  return v;
}

// ddmm.mmmm + hemisphere -> signed degrees; NaN when the field is no angle (minutes >= 60, beyond
// max_deg, a wrong hemisphere letter): a checksum proves the bytes arrived, not that they make
// sense.
double latlon(std::string_view v, std::string_view hemi, double max_deg) {
  const bool lat = max_deg == 90.0;
  if (hemi.size() != 1) return kNaN;
  const char h = hemi[0];
  if (!(lat ? (h == 'N' || h == 'S') : (h == 'E' || h == 'W'))) return kNaN;
  const double x = num(v);
  if (std::isnan(x) || x < 0) return kNaN;
  const double deg = std::floor(x / 100.0);
  const double minutes = x - deg * 100.0;
  if (minutes >= 60.0) return kNaN;
  const double val = deg + minutes / 60.0;
  if (val > max_deg) return kNaN;
  return (h == 'S' || h == 'W') ? -val : val;
}

int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

// Blocks of bytes scanned at once for a sentence's end and its commas: 16 with SSE2 (every x86-64),
// else 8 in a 64-bit word. The masks have bit k set for byte k of the block.
#if defined(__SSE2__) && !defined(HILBENCH_FORCE_SWAR)
constexpr size_t kBlock = 16;
inline __m128i load_block(const char* p) {
  return _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
}
inline uint32_t mask_of(__m128i v, char c) {
  return static_cast<uint32_t>(_mm_movemask_epi8(_mm_cmpeq_epi8(v, _mm_set1_epi8(c))));
}
#else
static_assert(std::endian::native == std::endian::little, "the word scans read bytes in order");
constexpr size_t kBlock = 8;
inline uint32_t mask_of(uint64_t x, char c) {
  constexpr uint64_t kOnes = 0x0101010101010101ULL, kLows = 0x7F7F7F7F7F7F7F7FULL;
  const uint64_t y = x ^ (kOnes * static_cast<uint8_t>(c));    // 0 where the byte is c
  const uint64_t high = ~(((y & kLows) + kLows) | y | kLows);  // its high bit set, exactly
  return static_cast<uint32_t>(((high >> 7) * 0x0102040810204080ULL) >> 56);  // gathered
}
inline uint64_t load_block(const char* p) {
  uint64_t w;
  std::memcpy(&w, p, 8);
  return w;
}
#endif
inline uint32_t ends_in_block(const char* p) {
  const auto v = load_block(p);
  return mask_of(v, '$') | mask_of(v, '\r') | mask_of(v, '\n');
}
inline uint32_t commas_in_block(const char* p) {
  return mask_of(load_block(p), ',');
}

// The XOR of a block's bytes, not yet folded to one byte (xor_fold does that).
inline uint64_t xor_block(const char* p) {
  uint64_t w[kBlock / 8];
  std::memcpy(w, p, kBlock);
  uint64_t x = 0;
  for (uint64_t v : w) x ^= v;
  return x;
}
inline uint8_t xor_fold(uint64_t x) {
  x ^= x >> 32, x ^= x >> 16, x ^= x >> 8;
  return static_cast<uint8_t>(x);
}

// Where in [p, end) the first '$', '\r' or '\n' is (end when none).
const char* sentence_end(const char* p, const char* end) {
  for (; end - p >= static_cast<ptrdiff_t>(kBlock); p += kBlock)
    if (const uint32_t m = ends_in_block(p); m != 0) return p + std::countr_zero(m);
  while (p < end && *p != '$' && *p != '\r' && *p != '\n') ++p;
  return p;
}

// A talker and type ("GNGGA") as one number, and the type's three letters likewise.
constexpr uint32_t code3(const char* t) {
  return static_cast<uint32_t>(static_cast<uint8_t>(t[0])) << 16 |
         static_cast<uint32_t>(static_cast<uint8_t>(t[1])) << 8 | static_cast<uint8_t>(t[2]);
}
uint64_t key_code(std::string_view key) {
  uint64_t k = 0;
  for (char c : key) k = k << 8 | static_cast<uint8_t>(c);
  return k;
}

// Field counts: the 4.0 layout, and the fields 4.10/4.11 add (RMC nav status, GSA system ID,
// GSV signal ID) accepted. Indexed by SentenceType.
// Indexed by SentenceType; `used`: the fields read (the key and those after it up to the last
// read), the only ones split out: the others are counted.
struct Layout {
  size_t min_fields, max_fields, used;
};
constexpr std::array<Layout, 8> kLayouts = {{{15, 15, 12},  // GGA
                                             {7, 8, 7},     // GLL
                                             {18, 19, 18},  // GSA
                                             {4, 21, 4},    // GSV
                                             {12, 14, 10},  // RMC
                                             {5, 5, 5},     // TXT
                                             {9, 10, 8},    // VTG
                                             {7, 7, 5}}};   // ZDA

bool is(std::string_view field, char c) {
  return field.size() == 1 && field[0] == c;
}

// The type of "GGA" etc. (the three letters after the talker), by kSentenceNames.
std::optional<SentenceType> type_of(const char* t) {
  const uint32_t code = code3(t);
  for (size_t k = 0; k < kSentenceNames.size(); ++k)
    if (code3(kSentenceNames[k].data()) == code) return static_cast<SentenceType>(k);
  return std::nullopt;
}

using gnss_time::civil_date;
using gnss_time::hms;
using gnss_time::kGpsEpochDays;
using gnss_time::kGpsUtcLeapSeconds;

}  // namespace

void NmeaParser::feed(const uint8_t* data, size_t n, double t_s, std::vector<Fix>& out) {
  stats_.bytes += n;
  const char* p = reinterpret_cast<const char*>(data);
  const char* const end = p + n;
  while (p < end) {
    if (!in_sentence_) {  // up to the next '$': line ends are framing, anything else is dropped
      while (p < end && (*p == '\r' || *p == '\n')) ++p;
      if (p == end) return;
      if (*p != '$') {
        const auto* dollar =
            static_cast<const char*>(std::memchr(p, '$', static_cast<size_t>(end - p)));
        uint64_t dropped = 0;
        for (const char* q = p; q < (dollar ? dollar : end); ++q)
          dropped += *q != '\r' && *q != '\n';
        stats_.dropped_bytes += dropped;
        if (!dollar) return;
        p = dollar;
      }
      ++p;
      in_sentence_ = true;
      line_.clear();
      continue;
    }
    // The sentence's body up to its end, or to the size limit and the byte after it.
    const size_t room = kMaxSentence - line_.size();
    const char* const limit = end - p > static_cast<ptrdiff_t>(room) ? p + room + 1 : end;
    const char* q = sentence_end(p, limit);
    if (q == limit && (limit != end || q - p > static_cast<ptrdiff_t>(room))) {
      // Longer than any sentence: dropped up to here, and what follows up to the next '$'.
      stats_.dropped_bytes += line_.size() + static_cast<size_t>(q - p);
      line_.clear();
      in_sentence_ = false;
      p = q;
    } else if (q == end) {  // the read ended inside the sentence
      line_.append(p, q);
      return;
    } else if (*q == '$') {  // a torn sentence: a new one starts
      stats_.dropped_bytes += line_.size() + static_cast<size_t>(q - p);
      line_.clear();
      p = q + 1;
    } else {
      if (line_.empty()) {
        sentence(std::string_view(p, static_cast<size_t>(q - p)), t_s, out);
      } else {
        line_.append(p, q);
        sentence(line_, t_s, out);
        line_.clear();
      }
      in_sentence_ = false;
      p = q + 1;
    }
  }
}

uint64_t ParserStats::of_type(std::string_view name) const {
  for (size_t k = 0; k < kSentenceNames.size(); ++k)
    if (kSentenceNames[k] == name) return by_type[k];
  return 0;
}

std::string ParserStats::summary() const {
  std::string s;
  for (size_t k = 0; k < kSentenceNames.size(); ++k)
    if (by_type[k] != 0)
      s += (s.empty() ? "" : ", ") + std::string(kSentenceNames[k]) + " " +
           std::to_string(by_type[k]);
  return s.empty() ? "none" : s;
}

void NmeaParser::flush(std::vector<Fix>& out) {
  close_epoch(out);
}

void NmeaParser::close_epoch(std::vector<Fix>& out) {
  if (epoch_open_ && epoch_position_) {
    // ISO 8601 from the time tag, with the date the epoch's RMC or ZDA (or an earlier one) gave.
    const std::string_view t = epoch_time_;
    if (t.size() >= 6) {
      std::string& iso = fix_.time_utc;
      iso.reserve(date_.size() + t.size() + 4);
      if (!date_.empty()) iso.append(date_).push_back('T');
      const char hh_mm[6] = {t[0], t[1], ':', t[2], t[3], ':'};
      iso.append(hh_mm, sizeof hh_mm).append(t.substr(4)).push_back('Z');
    }
    out.push_back(std::move(fix_));
    ++stats_.fixes;
  }
  epoch_open_ = false;
  epoch_time_.clear();
  epoch_position_ = epoch_gga_ = false;
  n_gsv_talkers_ = 0;
  fix_ = Fix{};
}

void NmeaParser::sentence(std::string_view s, double t_s, std::vector<Fix>& out) {
  // "...*HH": HH is the XOR of every byte before '*'.
  const size_t len = s.size();
  if (len < 3 || s[len - 3] != '*' || hexval(s[len - 2]) < 0 || hexval(s[len - 1]) < 0) {
    ++stats_.bad_checksum;
    return;
  }
  const size_t star = len - 3;
  const auto sum = static_cast<uint8_t>(hexval(s[len - 2]) * 16 + hexval(s[len - 1]));
  // The key, talker + type (e.g. GNGGA), up to the first comma; proprietary ($PUBX, ...) is not
  // read.
  const bool key_ok = star >= 5 && (star == 5 || s[5] == ',') && s[0] != 'P' && s[0] != ',' &&
                      s[1] != ',' && s[2] != ',' && s[3] != ',' && s[4] != ',';
  const auto known = key_ok ? type_of(s.data() + 2) : std::nullopt;
  if (!known) {
    uint8_t x = 0;
    for (size_t i = 0; i < star; ++i) x ^= static_cast<uint8_t>(s[i]);
    ++(x == sum ? stats_.unknown : stats_.bad_checksum);
    stats_.sentences += x == sum;
    return;
  }
  const std::string_view key = s.substr(0, 5);
  const SentenceType type = *known;
  const auto layout = kLayouts[static_cast<size_t>(type)];
  // One pass, 8 bytes at a time, for the checksum and the commas: n counts the fields, the first
  // layout.used are kept.
  auto& f = fields_;
  const size_t used = layout.used;
  size_t n = 0, start = 0;
  auto field_to = [&](size_t comma) {
    if (n < used) f[n] = std::string_view(s.data() + start, comma - start), start = comma + 1;
    ++n;
  };
  uint64_t x = 0;
  size_t i = 0;
  for (; i + kBlock <= star; i += kBlock) {
    x ^= xor_block(s.data() + i);
    uint32_t m = commas_in_block(s.data() + i);
    if (n >= used) {
      n += static_cast<size_t>(std::popcount(m));
      continue;
    }
    for (; m != 0; m &= m - 1) field_to(i + static_cast<size_t>(std::countr_zero(m)));
  }
  for (; i < star; ++i) {
    x ^= static_cast<uint8_t>(s[i]);
    if (s[i] == ',') field_to(i);
  }
  field_to(star);
  if (xor_fold(x) != sum) {
    ++stats_.bad_checksum;
    return;
  }
  ++stats_.sentences;
  if (n < layout.min_fields || n > layout.max_fields ||
      (type == SentenceType::kGsv && (n - 4) % 4 > 1)) {
    ++stats_.malformed;
    return;
  }
  ++stats_.by_type[static_cast<size_t>(type)];
  if (type == SentenceType::kTxt) {  // not part of any epoch
    texts_.push_back(std::string(f[3]) + " " + std::string(f[4]));
    if (texts_.size() > 32) texts_.pop_front();
    return;
  }
  // The epoch: a new time tag ends the one being assembled.
  const std::string_view tag =
      type == SentenceType::kGll ? f[5]
      : (type == SentenceType::kVtg || type == SentenceType::kGsa || type == SentenceType::kGsv)
          ? std::string_view()
          : f[1];
  if (!tag.empty() && epoch_open_ && !epoch_time_.empty() && tag != epoch_time_) {
    epoch_closer_ = epoch_last_;
    close_epoch(out);
  }
  if (!epoch_open_) {
    epoch_open_ = true;
    fix_.t_s = t_s;
  }
  if (!tag.empty() && epoch_time_.empty()) epoch_time_.assign(tag);
  auto position = [&](std::string_view lat, std::string_view ns, std::string_view lon,
                      std::string_view ew) {
    epoch_position_ = true;
    if (epoch_gga_) return;  // GGA's position (with its altitude) is the one kept
    fix_.lat_deg = latlon(lat, ns, 90.0);
    fix_.lon_deg = latlon(lon, ew, 180.0);
  };
  bool last_part = true;
  switch (type) {
    case SentenceType::kGga:
      epoch_gga_ = false;  // GGA's position replaces one from RMC or GLL
      position(f[2], f[3], f[4], f[5]);
      epoch_gga_ = true;
      fix_.fix_quality = count(f[6]);
      fix_.num_sats = count(f[7]);
      fix_.hdop = num(f[8]);
      fix_.alt_msl_m = num(f[9]);
      fix_.geoid_sep_m = num(f[11]);
      break;
    case SentenceType::kRmc: {
      const std::string_view d = f[9];  // ddmmyy
      if (d.size() == 6) {
        const char iso[10] = {'2', '0', d[4], d[5], '-', d[2], d[3], '-', d[0], d[1]};
        date_.assign(iso, sizeof iso);
      }
      position(f[3], f[4], f[5], f[6]);
      if (!epoch_gga_) fix_.fix_quality = is(f[2], 'A') ? 1 : 0;  // A valid, V warning
      const double kn = num(f[7]);
      if (!std::isnan(kn)) fix_.speed_mps = kn * 0.514444;
      const double course = num(f[8]);
      if (!std::isnan(course)) fix_.course_deg = course;
      break;
    }
    case SentenceType::kGll:
      position(f[1], f[2], f[3], f[4]);
      if (!epoch_gga_) fix_.fix_quality = is(f[6], 'A') ? 1 : 0;  // A valid, V not
      break;
    case SentenceType::kVtg: {
      const double kmh = num(f[7]);
      if (!std::isnan(kmh)) fix_.speed_mps = kmh / 3.6;
      const double course = num(f[1]);
      if (!std::isnan(course)) fix_.course_deg = course;
      break;
    }
    case SentenceType::kGsa: {
      const int ft = count(f[2]);
      if (ft >= 1 && ft <= 3) fix_.fix_type = ft;
      if (std::isnan(fix_.pdop)) fix_.pdop = num(f[15]);
      if (std::isnan(fix_.hdop)) fix_.hdop = num(f[16]);
      if (std::isnan(fix_.vdop)) fix_.vdop = num(f[17]);
      break;
    }
    case SentenceType::kGsv: {
      // One count per constellation (4.10 may repeat a constellation once per signal).
      const auto talker =
          static_cast<uint16_t>(static_cast<uint8_t>(key[0]) << 8 | static_cast<uint8_t>(key[1]));
      uint16_t* const seen_end = gsv_talkers_.data() + n_gsv_talkers_;
      if (is(f[2], '1') && std::find(gsv_talkers_.data(), seen_end, talker) == seen_end &&
          n_gsv_talkers_ < gsv_talkers_.size()) {
        gsv_talkers_[n_gsv_talkers_++] = talker;
        fix_.sats_in_view += count(f[3]);
      }
      last_part = f[1] == f[2];
      break;
    }
    case SentenceType::kZda:
      if (f[4].size() == 4 && f[3].size() == 2 && f[2].size() == 2)
        date_.assign(f[4]).append("-").append(f[3]).append("-").append(f[2]);
      break;
    default:
      break;
  }
  const uint64_t k = key_code(key);
  epoch_last_ = last_part ? k : 0;
  // The sentence that ended the last epoch ends this one too: no waiting for the next.
  if (last_part && k == epoch_closer_ && !epoch_time_.empty()) close_epoch(out);
}

std::string ubx_frame(uint8_t cls, uint8_t id, const std::string& payload) {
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

void GnssStreamParser::feed(const uint8_t* data, size_t n, double t_s, std::vector<Fix>& out) {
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

void GnssStreamParser::frame(uint8_t cls, uint8_t id, const std::vector<uint8_t>& p, double t_s,
                             std::vector<Fix>& out) {
  if (cls == ubx::kClsNav && id == ubx::kNavPvt && p.size() >= 92) {
    ++ubx_.nav_pvt;
    Fix f;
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
  } else if (cls == ubx::kClsNav && id == ubx::kNavPosllh &&
             p.size() >= 28) {  // NAV-POSLLH: a position, no time or fix type
    ++ubx_.nav_posllh;
    Fix f;
    f.t_s = t_s;
    f.lon_deg = checked_angle(le<int32_t>(p, 4) * 1e-7, 180.0);
    f.lat_deg = checked_angle(le<int32_t>(p, 8) * 1e-7, 90.0);
    f.alt_hae_direct_m = le<int32_t>(p, 12) * 1e-3;
    f.alt_msl_m = le<int32_t>(p, 16) * 1e-3;
    f.fix_quality = 1;
    out.push_back(f);
  } else if (cls == ubx::kClsNav && id == ubx::kNavSol && p.size() >= 52) {  // ECEF, GPS time
    ++ubx_.nav_sol;
    Fix f;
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
  } else if (cls == ubx::kClsCfg && id == ubx::kCfgPrt && p.size() >= 20) {  // a poll's answer
    ++ubx_.other;
    last_port_ = {p[0], le<uint32_t>(p, 8), last_port_.seq + 1};
  } else if (cls == ubx::kClsMon && id == ubx::kMonVer && p.size() >= 40 &&
             (p.size() - 40) % 30 == 0) {
    ++ubx_.other;
    auto text = [&](size_t at, size_t n) {
      std::string t(reinterpret_cast<const char*>(p.data()) + at, n);
      t.resize(std::strlen(t.c_str()));
      return t;
    };
    Version v{text(0, 30), text(30, 10), {}, last_version_.seq + 1};
    for (size_t at = 40; at + 30 <= p.size(); at += 30) v.extensions.push_back(text(at, 30));
    last_version_ = std::move(v);
  } else if (cls == ubx::kClsAck && (id == ubx::kAckAck || id == ubx::kAckNak) && p.size() >= 2) {
    ++(id == ubx::kAckAck ? ubx_.ack : ubx_.nak);
    last_ack_ = {p[0], p[1], id == ubx::kAckAck, last_ack_.seq + 1};
  } else {
    ++ubx_.other;
  }
}

Driver::Driver(const std::string& device_path, int baud, core::Clock& clock, RawSink raw)
    : clock_(clock),
      port_(device_path, baud, &clock),
      raw_(std::move(raw)),
      baud_(baud),
      opened_baud_(baud) {}

void Driver::send_cfg(uint8_t id, const std::string& payload, const std::string& what,
                      std::vector<Fix>& out) {
  const uint64_t before = parser_.last_ack().seq;
  port_.write(ubx_frame(ubx::kClsCfg, id, payload));
  // The ACK leaves after what the receiver had already queued: up to an epoch's NMEA (~1000
  // bytes: 1 s at 9600 baud), then the ACK itself.
  const double wait_s = 1.0 + 1000 * 10.0 / baud_;
  const double deadline = clock_.now_s() + wait_s;
  while (clock_.now_s() < deadline) {
    poll_until(deadline, out);
    const auto& a = parser_.last_ack();
    if (a.seq != before && a.cls == ubx::kClsCfg && a.id == id) {
      if (!a.ack) throw DeviceError("BN-250 on " + port_.path() + ": " + what + " refused (NAK)");
      changed_ = true;
      return;
    }
  }
  char secs[16];
  std::snprintf(secs, sizeof secs, "%.1f", wait_s);
  throw DeviceError("BN-250 on " + port_.path() + ": no ACK to " + what + " within " + secs +
                    " s at " + std::to_string(baud_) +
                    " baud (is it a u-blox receiver, at this baud rate, with UBX input enabled?)");
}

void Driver::configure_rate(int rate_hz, std::vector<Fix>& out) {
  if (rate_hz < 1 || rate_hz > 10)
    throw DeviceError("BN-250: rate " + std::to_string(rate_hz) + " Hz is not 1..10");
  const auto ms = static_cast<uint16_t>(1000 / rate_hz);
  const std::string payload = {
      static_cast<char>(ms & 0xFF), static_cast<char>(ms >> 8), 1, 0, 0, 0};  // navRate 1, UTC
  send_cfg(ubx::kCfgRate, payload, "CFG-RATE " + std::to_string(rate_hz) + " Hz", out);
}

void Driver::enable_message(uint8_t cls, uint8_t id, uint8_t rate, std::vector<Fix>& out) {
  char what[40];
  std::snprintf(what, sizeof what, "CFG-MSG %02X %02X rate %u", cls, id, rate);
  send_cfg(ubx::kCfgMsg,
           std::string{static_cast<char>(cls), static_cast<char>(id), static_cast<char>(rate)},
           what, out);
}

void Driver::use_nmea(std::vector<Fix>& out) {
  enable_message(ubx::kClsNav, ubx::kNavPvt, 0, out);
  // The M8's power-up set, whatever a tool or an earlier run left switched off.
  for (uint8_t nmea_id = ubx::kNmeaGga; nmea_id <= ubx::kNmeaVtg; ++nmea_id)
    enable_message(ubx::kClsNmea, nmea_id, 1, out);
}

void Driver::use_ubx(std::vector<Fix>& out) {
  enable_message(ubx::kClsNav, ubx::kNavPvt, 1, out);  // every epoch
  // NMEA off (GGA, GLL, GSA, GSV, RMC, VTG): one solution per epoch, in a quarter of the bytes.
  for (uint8_t nmea_id = ubx::kNmeaGga; nmea_id <= ubx::kNmeaVtg; ++nmea_id)
    enable_message(ubx::kClsNmea, nmea_id, 0, out);
}

int Driver::find_baud(std::vector<Fix>& out, const std::vector<int>& prefer) {
  std::vector<int> order = prefer;
  order.push_back(baud_);
  for (int b : {9600, 115200, 38400, 57600, 19200, 230400, 4800, 460800, 921600})
    order.push_back(b);
  std::vector<int> tried;
  for (int b : order) {
    if (std::find(tried.begin(), tried.end(), b) != tried.end()) continue;
    tried.push_back(b);
    if (b != baud_) {
      port_.set_baud(b);
      baud_ = b;
    }
    const uint64_t nmea0 = parser_.nmea_stats().sentences, ubx0 = parser_.ubx_stats().frames;
    port_.write(ubx_frame(ubx::kClsMon, ubx::kMonVer, ""));
    const double deadline = clock_.now_s() + 2.2;
    while (clock_.now_s() < deadline) {
      poll_until(deadline, out);
      if (parser_.ubx_stats().frames > ubx0 || parser_.nmea_stats().sentences >= nmea0 + 2) {
        if (!found_baud_) found_baud_ = b;
        return b;
      }
    }
  }
  std::string rates;
  for (int b : tried) rates += (rates.empty() ? "" : ", ") + std::to_string(b);
  throw DeviceError("BN-250 on " + port_.path() +
                    ": no NMEA sentence or UBX frame with a good checksum at " + rates + " baud");
}

std::string Driver::identify(std::vector<Fix>& out) {
  const uint64_t before = parser_.last_version().seq;
  port_.write(ubx_frame(ubx::kClsMon, ubx::kMonVer, ""));
  const double deadline = clock_.now_s() + 1.0;
  while (clock_.now_s() < deadline) {
    poll_until(deadline, out);
    const auto& v = parser_.last_version();
    if (v.seq != before) {
      std::string s = v.software + ", hardware " + v.hardware;
      for (const auto& x : v.extensions) s += ", " + x;
      return s;
    }
  }
  return "";
}

void Driver::release() noexcept {
  if (!changed_) return;
  try {
    std::vector<Fix> ignored;
    // clearMask 0, saveMask 0, loadMask: every section (u-blox M8 CFG-CFG). The ACK comes at the
    // present rate; then the receiver runs its saved configuration.
    std::string p(12, '\0');
    p[8] = static_cast<char>(0x1F), p[9] = static_cast<char>(0x06);
    send_cfg(ubx::kCfgCfg, p, "CFG-CFG load", ignored);
    changed_ = false;
    // Its saved rate: where this port was opened (the station's), else the factory's 9600.
    find_baud(ignored, {opened_baud_, 9600});
  } catch (...) {  // teardown: a receiver that went away is the run's error already
  }
}

void Driver::set_baud(int baud, std::vector<Fix>& out) {
  core::baud_constant(baud);  // a rate termios knows, or core::SerialError
  std::string p(20, '\0');
  p[0] = 1;  // UART1
  auto put32 = [&](size_t at, uint32_t v) {
    for (int k = 0; k < 4; ++k) p[at + k] = static_cast<char>((v >> (8 * k)) & 0xFF);
  };
  put32(4, 0x000008D0);  // 8N1
  put32(8, static_cast<uint32_t>(baud));
  p[12] = 0x03, p[14] = 0x03;  // in and out: UBX + NMEA
  // The ACK comes at the old rate; then both ends move, and a poll at the new rate proves it. An
  // ACK lost in a full transmit buffer (output beyond the old rate) does not mean the receiver
  // stayed: the poll at the new rate says.
  std::string no_ack;
  try {
    send_cfg(ubx::kCfgPrt, p, "CFG-PRT " + std::to_string(baud) + " baud", out);
  } catch (const DeviceError& e) {
    if (std::string(e.what()).find("(NAK)") != std::string::npos) throw;
    no_ack = e.what();
  }
  port_.set_baud(baud);
  const int old_baud = baud_;
  baud_ = baud;
  const uint64_t before = parser_.last_port().seq;
  port_.write(ubx_frame(ubx::kClsCfg, ubx::kCfgPrt, std::string(1, '\x01')));
  const double deadline = clock_.now_s() + 1.0;
  while (clock_.now_s() < deadline) {
    poll_until(deadline, out);
    const auto& port = parser_.last_port();
    if (port.seq != before) {
      if (port.baud != static_cast<uint32_t>(baud))
        throw DeviceError("BN-250 on " + port_.path() + ": after CFG-PRT the port reports " +
                          std::to_string(port.baud) + " baud, not " + std::to_string(baud));
      changed_ = true;
      return;
    }
  }
  if (!no_ack.empty()) throw DeviceError(no_ack + "; and no answer at " + std::to_string(baud));
  throw DeviceError("BN-250 on " + port_.path() + ": no answer at " + std::to_string(baud) +
                    " baud after CFG-PRT (it acknowledged at " + std::to_string(old_baud) + ")");
}

void Driver::poll(int timeout_ms, std::vector<Fix>& out) {
  poll_until(clock_.now_s() + timeout_ms / 1000.0, out);
}

void Driver::poll_until(double deadline_s, std::vector<Fix>& out) {
  uint8_t b[2048];
  const size_t n = port_.read_until(b, sizeof b, deadline_s);
  if (!n) return;
  const double t = clock_.now_s();
  if (raw_) raw_(b, n, t);
  parser_.feed(b, n, t, out);
}

}  // namespace hilbench::sensors::bn250
