#include "hilbench/sensors/nmea.hpp"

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
#include <optional>

#include "gnss_time.hpp"

namespace hilbench::sensors::nmea {

uint8_t checksum(const std::string& body) {
  uint8_t c = 0;
  for (char ch : body) c ^= static_cast<uint8_t>(ch);
  return c;
}

std::string sentence(const std::string& body) {
  char tail[8];
  std::snprintf(tail, sizeof tail, "*%02X\r\n", checksum(body));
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

void Parser::feed(const uint8_t* data, size_t n, double t_s, std::vector<GnssFix>& out) {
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

uint64_t Stats::of_type(std::string_view name) const {
  for (size_t k = 0; k < kSentenceNames.size(); ++k)
    if (kSentenceNames[k] == name) return by_type[k];
  return 0;
}

std::string Stats::summary() const {
  std::string s;
  for (size_t k = 0; k < kSentenceNames.size(); ++k)
    if (by_type[k] != 0)
      s += (s.empty() ? "" : ", ") + std::string(kSentenceNames[k]) + " " +
           std::to_string(by_type[k]);
  return s.empty() ? "none" : s;
}

void Parser::flush(std::vector<GnssFix>& out) {
  close_epoch(out);
}

void Parser::close_epoch(std::vector<GnssFix>& out) {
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
  fix_ = GnssFix{};
}

void Parser::sentence(std::string_view s, double t_s, std::vector<GnssFix>& out) {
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

}  // namespace hilbench::sensors::nmea
