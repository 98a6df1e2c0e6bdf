#include "hilbench/sensors/bn250.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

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

std::vector<std::string> fields(const std::string& s) {
  std::vector<std::string> f;
  std::string cur;
  for (char c : s) {
    if (c == ',') {
      f.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  f.push_back(cur);
  return f;
}

double num(const std::string& s) {
  if (s.empty()) return std::nan("");
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  return (end && *end == '\0') ? v : std::nan("");
}

// ddmm.mmmm + hemisphere -> signed degrees; NaN when the field is no angle (minutes >= 60, beyond
// max_deg, a wrong hemisphere letter): a checksum proves the bytes arrived, not that they make
// sense.
double latlon(const std::string& v, const std::string& hemi, double max_deg) {
  const double x = num(v);
  if (std::isnan(x) || x < 0) return std::nan("");
  const bool lat = max_deg == 90.0;
  if (!(lat ? (hemi == "N" || hemi == "S") : (hemi == "E" || hemi == "W"))) return std::nan("");
  const double deg = std::floor(x / 100.0);
  const double minutes = x - deg * 100.0;
  if (minutes >= 60.0) return std::nan("");
  const double val = deg + minutes / 60.0;
  if (val > max_deg) return std::nan("");
  return (hemi == "S" || hemi == "W") ? -val : val;
}

int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

std::string iso_time(const std::string& date, const std::string& hhmmss) {
  if (hhmmss.size() < 6) return "";
  std::string t = hhmmss.substr(0, 2) + ":" + hhmmss.substr(2, 2) + ":" + hhmmss.substr(4);
  return (date.empty() ? std::string() : date + "T") + t + "Z";
}

}  // namespace

void NmeaParser::feed(const uint8_t* data, size_t n, double t_s, std::vector<Fix>& out) {
  stats_.bytes += n;
  for (size_t i = 0; i < n; ++i) {
    const char c = static_cast<char>(data[i]);
    if (c == '$') {
      if (in_sentence_) stats_.dropped_bytes += line_.size();  // a torn sentence
      line_.clear();
      in_sentence_ = true;
    } else if (!in_sentence_) {
      ++stats_.dropped_bytes;
    } else if (c == '\r' || c == '\n') {
      sentence(line_, t_s, out);
      line_.clear();
      in_sentence_ = false;
    } else if (line_.size() >= kMaxSentence) {
      stats_.dropped_bytes += line_.size() + 1;
      line_.clear();
      in_sentence_ = false;
    } else {
      line_ += c;
    }
  }
}

std::string ParserStats::summary() const {
  std::string s;
  for (const auto& [type, n] : by_type)
    s += (s.empty() ? "" : ", ") + type + " " + std::to_string(n);
  return s.empty() ? "none" : s;
}

void NmeaParser::flush(std::vector<Fix>& out) {
  close_epoch(out);
}

void NmeaParser::close_epoch(std::vector<Fix>& out) {
  if (epoch_open_ && epoch_position_) {
    if (!fix_.time_utc.empty() && fix_.time_utc.find('T') == std::string::npos && !date_.empty())
      fix_.time_utc = date_ + "T" + fix_.time_utc;
    out.push_back(fix_);
    ++stats_.fixes;
  }
  epoch_open_ = false;
  epoch_time_.clear();
  epoch_position_ = epoch_gga_ = false;
  epoch_gsv_talkers_.clear();
  fix_ = Fix{};
}

void NmeaParser::sentence(const std::string& s, double t_s, std::vector<Fix>& out) {
  const auto star = s.rfind('*');
  if (star == std::string::npos || star + 3 != s.size() || hexval(s[star + 1]) < 0 ||
      hexval(s[star + 2]) < 0 ||
      nmea_checksum(s.substr(0, star)) != hexval(s[star + 1]) * 16 + hexval(s[star + 2])) {
    ++stats_.bad_checksum;
    return;
  }
  ++stats_.sentences;
  const auto f = fields(s.substr(0, star));
  const std::string& key = f[0];           // talker + type, e.g. GNGGA
  if (key.size() != 5 || key[0] == 'P') {  // proprietary ($PUBX, ...) or no talker
    ++stats_.unknown;
    return;
  }
  const std::string type = key.substr(2);
  // Field counts: the 4.0 layout, and the fields 4.10/4.11 add (RMC nav status, GSA system ID,
  // GSV signal ID) accepted.
  const std::map<std::string, std::pair<size_t, size_t>> kFields = {
      {"GGA", {15, 15}}, {"RMC", {12, 14}}, {"VTG", {9, 10}}, {"GSA", {18, 19}},
      {"GSV", {4, 21}},  {"GLL", {7, 8}},   {"ZDA", {7, 7}},  {"TXT", {5, 5}}};
  const auto known = kFields.find(type);
  if (known == kFields.end()) {
    ++stats_.unknown;
    return;
  }
  if (f.size() < known->second.first || f.size() > known->second.second ||
      (type == "GSV" && (f.size() - 4) % 4 > 1)) {
    ++stats_.malformed;
    return;
  }
  ++stats_.by_type[type];
  if (type == "TXT") {  // not part of any epoch
    texts_.push_back(f[3] + " " + f[4]);
    if (texts_.size() > 32) texts_.pop_front();
    return;
  }
  // The epoch: a new time tag ends the one being assembled.
  std::string tag = type == "GLL"                                       ? f[5]
                    : (type == "VTG" || type == "GSA" || type == "GSV") ? ""
                                                                        : f[1];
  if (!tag.empty() && epoch_open_ && !epoch_time_.empty() && tag != epoch_time_) {
    epoch_closer_ = epoch_last_;
    close_epoch(out);
  }
  if (!epoch_open_) {
    epoch_open_ = true;
    fix_.t_s = t_s;
  }
  if (!tag.empty() && epoch_time_.empty()) {
    epoch_time_ = tag;
    fix_.time_utc = iso_time(date_, tag);
  }
  auto position = [&](const std::string& lat, const std::string& ns, const std::string& lon,
                      const std::string& ew) {
    epoch_position_ = true;
    if (epoch_gga_) return;  // GGA's position (with its altitude) is the one kept
    fix_.lat_deg = latlon(lat, ns, 90.0);
    fix_.lon_deg = latlon(lon, ew, 180.0);
  };
  bool last_part = true;
  if (type == "GGA") {
    epoch_gga_ = false;  // GGA's position replaces one from RMC or GLL
    position(f[2], f[3], f[4], f[5]);
    epoch_gga_ = true;
    fix_.fix_quality = std::atoi(f[6].c_str());
    fix_.num_sats = std::atoi(f[7].c_str());
    fix_.hdop = num(f[8]);
    fix_.alt_msl_m = num(f[9]);
    fix_.geoid_sep_m = num(f[11]);
  } else if (type == "RMC") {
    if (f[9].size() == 6)
      date_ = "20" + f[9].substr(4, 2) + "-" + f[9].substr(2, 2) + "-" + f[9].substr(0, 2);
    if (fix_.time_utc.find('T') == std::string::npos) fix_.time_utc = iso_time(date_, epoch_time_);
    position(f[3], f[4], f[5], f[6]);
    if (!epoch_gga_) fix_.fix_quality = f[2] == "A" ? 1 : 0;  // A valid, V warning
    const double kn = num(f[7]);
    if (!std::isnan(kn)) fix_.speed_mps = kn * 0.514444;
    const double course = num(f[8]);
    if (!std::isnan(course)) fix_.course_deg = course;
  } else if (type == "GLL") {
    position(f[1], f[2], f[3], f[4]);
    if (!epoch_gga_) fix_.fix_quality = f[6] == "A" ? 1 : 0;  // A valid, V not
  } else if (type == "VTG") {
    const double kmh = num(f[7]);
    if (!std::isnan(kmh)) fix_.speed_mps = kmh / 3.6;
    const double course = num(f[1]);
    if (!std::isnan(course)) fix_.course_deg = course;
  } else if (type == "GSA") {
    const int ft = std::atoi(f[2].c_str());
    if (ft >= 1 && ft <= 3) fix_.fix_type = ft;
    if (std::isnan(fix_.pdop)) fix_.pdop = num(f[15]);
    if (std::isnan(fix_.hdop)) fix_.hdop = num(f[16]);
    if (std::isnan(fix_.vdop)) fix_.vdop = num(f[17]);
  } else if (type == "GSV") {
    // One count per constellation (4.10 may repeat a constellation once per signal).
    if (f[2] == "1" && epoch_gsv_talkers_.insert(key.substr(0, 2)).second)
      fix_.sats_in_view += std::atoi(f[3].c_str());
    last_part = f[1] == f[2];
  } else if (type == "ZDA") {
    if (f[4].size() == 4 && f[3].size() == 2 && f[2].size() == 2)
      date_ = f[4] + "-" + f[3] + "-" + f[2];
    if (fix_.time_utc.find('T') == std::string::npos) fix_.time_utc = iso_time(date_, epoch_time_);
  }
  epoch_last_ = last_part ? key : "";
  // The sentence that ended the last epoch ends this one too: no waiting for the next.
  if (last_part && key == epoch_closer_ && !epoch_time_.empty()) close_epoch(out);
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
      nmea_.feed(&c, 1, t_s, out);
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
    } else {
      ++ubx_.bad_checksum;
    }
    buf_.clear();
  }
}

void GnssStreamParser::frame(uint8_t cls, uint8_t id, const std::vector<uint8_t>& p, double t_s,
                             std::vector<Fix>& out) {
  if (cls == 0x01 && id == 0x07 && p.size() >= 92) {  // NAV-PVT
    ++ubx_.nav_pvt;
    Fix f;
    f.t_s = t_s;
    char b[40];
    const int nano = le<int32_t>(p, 16);
    // UTC from the date/time fields; nano may be negative (the second not yet complete).
    double sec = p[10] + nano * 1e-9;
    std::snprintf(b, sizeof b, "%04u-%02u-%02uT%02u:%02u:%05.2fZ", le<uint16_t>(p, 4), p[6], p[7],
                  p[8], p[9], sec);
    f.time_utc = b;
    const uint8_t fix_type = p[20];
    const bool ok = (p[21] & 0x01) != 0;  // gnssFixOK
    f.fix_quality = ok && fix_type >= 2 && fix_type <= 4 ? 1 : 0;
    f.fix_type = fix_type == 2 ? 2 : (fix_type == 3 || fix_type == 4) ? 3 : 1;
    f.num_sats = p[23];
    f.lon_deg = le<int32_t>(p, 24) * 1e-7;
    f.lat_deg = le<int32_t>(p, 28) * 1e-7;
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
  } else if (cls == 0x01 && id == 0x02 &&
             p.size() >= 28) {  // NAV-POSLLH: a position, no time or fix type
    ++ubx_.nav_posllh;
    Fix f;
    f.t_s = t_s;
    f.lon_deg = le<int32_t>(p, 4) * 1e-7;
    f.lat_deg = le<int32_t>(p, 8) * 1e-7;
    f.alt_hae_direct_m = le<int32_t>(p, 12) * 1e-3;
    f.alt_msl_m = le<int32_t>(p, 16) * 1e-3;
    f.fix_quality = 1;
    out.push_back(f);
  } else if (cls == 0x05 && (id == 0x01 || id == 0x00) && p.size() >= 2) {
    ++(id == 0x01 ? ubx_.ack : ubx_.nak);
    last_ack_ = {p[0], p[1], id == 0x01, last_ack_.seq + 1};
  } else {
    ++ubx_.other;
  }
}

Driver::Driver(const std::string& device_path, int baud, const core::SimClock& clock, RawSink raw)
    : port_(device_path, baud), clock_(clock), raw_(std::move(raw)) {}

void Driver::configure_rate(int rate_hz, std::vector<Fix>& out) {
  if (rate_hz < 1 || rate_hz > 10)
    throw DeviceError("BN-250: rate " + std::to_string(rate_hz) + " Hz is not 1..10");
  const auto ms = static_cast<uint16_t>(1000 / rate_hz);
  const std::string payload = {
      static_cast<char>(ms & 0xFF), static_cast<char>(ms >> 8), 1, 0, 0, 0};  // navRate 1, UTC
  const uint64_t before = parser_.last_ack().seq;
  port_.write(ubx_frame(0x06, 0x08, payload));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(1000);
  while (std::chrono::steady_clock::now() < deadline) {
    poll(20, out);
    const auto& a = parser_.last_ack();
    if (a.seq != before && a.cls == 0x06 && a.id == 0x08) {
      if (!a.ack)
        throw DeviceError("BN-250 on " + port_.path() + ": CFG-RATE " + std::to_string(rate_hz) +
                          " Hz refused (NAK)");
      return;
    }
  }
  throw DeviceError("BN-250 on " + port_.path() + ": no ACK to CFG-RATE " +
                    std::to_string(rate_hz) +
                    " Hz within 1 s (is it a u-blox receiver, and is UBX input enabled?)");
}

void Driver::poll(int timeout_ms, std::vector<Fix>& out) {
  uint8_t b[2048];
  const size_t n = port_.read(b, sizeof b, timeout_ms);
  if (!n) return;
  const double t = clock_.now_s();
  if (raw_) raw_(b, n, t);
  parser_.feed(b, n, t, out);
}

std::string epoch_sentences(const Site& site, double t_s) {
  const double tod = std::fmod(site.start_utc_s + t_s, 86400.0);
  const int hh = static_cast<int>(tod / 3600), mm = static_cast<int>(std::fmod(tod, 3600) / 60);
  const double ss = std::fmod(tod, 60.0);
  char time[16];
  std::snprintf(time, sizeof time, "%02d%02d%05.2f", hh, mm, ss);
  auto dm = [](double deg, int width) {
    const double a = std::abs(deg);
    const int d = static_cast<int>(a);
    char b[24];
    std::snprintf(b, sizeof b, "%0*d%08.5f", width, d, (a - d) * 60.0);
    return std::string(b);
  };
  const std::string lat = dm(site.lat_deg, 2) + (site.lat_deg < 0 ? ",S" : ",N");
  const std::string lon = dm(site.lon_deg, 3) + (site.lon_deg < 0 ? ",W" : ",E");
  const std::string ddmmyy =
      site.date.substr(8, 2) + site.date.substr(5, 2) + site.date.substr(2, 2);
  char b[160];
  std::string out;
  std::snprintf(b, sizeof b, "GNGGA,%s,%s,%s,1,12,0.91,%.1f,M,%.1f,M,,", time, lat.c_str(),
                lon.c_str(), site.alt_msl_m, site.geoid_sep_m);
  out += nmea_sentence(b);
  std::snprintf(b, sizeof b, "GNRMC,%s,A,%s,%s,0.000,,%s,,,A", time, lat.c_str(), lon.c_str(),
                ddmmyy.c_str());
  out += nmea_sentence(b);
  out += nmea_sentence("GNVTG,,T,,M,0.000,N,0.000,K,A");
  return out;
}

Simulator::Simulator(const core::SimClock& clock, Site site, int rate_hz)
    : clock_(clock), site_(std::move(site)), rate_hz_(rate_hz) {}

Simulator::~Simulator() {
  stop();
}

void Simulator::start() {
  running_ = true;
  thread_ = std::thread([this] { run(); });
}

void Simulator::stop() {
  running_ = false;
  if (thread_.joinable()) thread_.join();
}

// The receiver's UBX input: CFG-RATE changes the rate (ACK), other CFG messages are acknowledged,
// a bad checksum is ignored (as the receiver does).
void Simulator::handle_input(std::vector<uint8_t>& in) {
  for (;;) {
    size_t i = 0;
    while (i + 1 < in.size() && !(in[i] == 0xB5 && in[i + 1] == 0x62)) ++i;
    in.erase(in.begin(), in.begin() + static_cast<long>(i));
    if (in.size() < 8) return;
    const size_t len = in[4] | (in[5] << 8);
    if (len > 512) {  // no CFG message is this long: a false sync
      in.erase(in.begin());
      continue;
    }
    if (in.size() < 8 + len) return;
    uint8_t a = 0, b = 0;
    for (size_t k = 2; k < 6 + len; ++k)
      a = static_cast<uint8_t>(a + in[k]), b = static_cast<uint8_t>(b + a);
    const uint8_t cls = in[2], id = in[3];
    if (a == in[6 + len] && b == in[7 + len] && cls == 0x06) {
      bool ok = true;
      if (id == 0x08 && len >= 6) {
        const int ms = in[6] | (in[7] << 8);
        ok = ms >= 100 && ms <= 1000;  // 1..10 Hz
        if (ok) rate_hz_ = 1000 / ms, rate_changed_ = true;
      }
      pty_.write_all(ubx_frame(0x05, ok ? 0x01 : 0x00,
                               std::string{static_cast<char>(cls), static_cast<char>(id)}),
                     running_);
    }
    in.erase(in.begin(), in.begin() + static_cast<long>(8 + len));
  }
}

void Simulator::run() {
  double t_next = 0;
  std::vector<uint8_t> in;
  while (running_) {
    while (running_ && clock_.now_s() < t_next) {
      if (rate_changed_.exchange(false)) {  // the next epoch on the new rate's grid
        t_next = std::ceil(clock_.now_s() * rate_hz_) / rate_hz_;
        continue;
      }
      uint8_t buf[256];
      const ssize_t n = ::read(pty_.master_fd(), buf, sizeof buf);
      if (n > 0 && !dead_) {
        in.insert(in.end(), buf, buf + n);
        handle_input(in);
      }
      std::this_thread::sleep_for(std::min(clock_.wall_for_s(t_next - clock_.now_s()),
                                           std::chrono::nanoseconds(2'000'000)));
    }
    if (!running_) break;
    if (!dead_) pty_.write_all(epoch_sentences(site_, t_next), running_);
    t_next += 1.0 / rate_hz_;  // epochs on the current rate's grid
  }
}

}  // namespace hilbench::sensors::bn250
