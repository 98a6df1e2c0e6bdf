#include "hilbench/sensors/hmr2300r.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string_view>

namespace hilbench::sensors::hmr2300r {

const char* format_name(Format f) {
  return f == Format::kBinary ? "binary" : "ascii";
}

Format parse_format(const std::string& s) {
  if (s == "binary") return Format::kBinary;
  if (s == "ascii") return Format::kAscii;
  throw std::invalid_argument("HMR2300R format '" + s + "': expected ascii or binary");
}

Counts counts_from_gauss(const std::array<double, 3>& g) {
  auto c = [](double v) {
    const long r = std::lround(v * kCountsPerGauss);
    return static_cast<int16_t>(std::clamp<long>(r, -kMaxCounts, kMaxCounts));
  };
  return {c(g[0]), c(g[1]), c(g[2])};
}

std::array<double, 3> gauss_from_counts(const Counts& c) {
  return {c.x / kCountsPerGauss, c.y / kCountsPerGauss, c.z / kCountsPerGauss};
}

std::string encode_binary(const Counts& c) {
  std::string s(kBinaryFrameBytes, '\0');
  const int16_t v[3] = {c.x, c.y, c.z};
  for (int i = 0; i < 3; ++i) {  // 16-bit two's complement, high byte first (datasheet examples)
    const auto u = static_cast<uint16_t>(v[i]);
    s[2 * i] = static_cast<char>(u >> 8);
    s[2 * i + 1] = static_cast<char>(u & 0xFF);
  }
  s[6] = static_cast<char>(kCR);
  return s;
}

std::string encode_ascii(const Counts& c) {
  std::string s;
  const int16_t v[3] = {c.x, c.y, c.z};
  char field[16];
  for (int i = 0; i < 3; ++i) {
    const int a = std::abs(static_cast<int>(v[i]));
    std::snprintf(field, sizeof field, "%c%02d,%03d  ", v[i] < 0 ? '-' : '+', a / 1000, a % 1000);
    s += field;
  }
  s += static_cast<char>(kCR);
  return s;
}

std::optional<Counts> parse_ascii_sample(const std::string& line) {
  // Tokens: an optional sign, then digits with at most one comma; spaces stand for '+' or zeros.
  int vals[3];
  int nvals = 0;
  size_t i = 0;
  const size_t n = line.size();
  while (i < n) {
    while (i < n && line[i] == ' ') ++i;
    if (i >= n) break;
    int sign = 1;
    if (line[i] == '+' || line[i] == '-') {
      sign = line[i] == '-' ? -1 : 1;
      ++i;
      while (i < n && line[i] == ' ') ++i;  // "- 2,456": sign, then leading zeros sent as spaces
    }
    int digits = 0, commas = 0;
    long v = 0;
    while (i < n && (std::isdigit(static_cast<unsigned char>(line[i])) || line[i] == ',')) {
      if (line[i] == ',') {
        if (++commas > 1) return std::nullopt;
      } else {
        v = v * 10 + (line[i] - '0');
        if (++digits > 6) return std::nullopt;
      }
      ++i;
    }
    if (digits == 0 || nvals == 3) return std::nullopt;
    if (i < n && line[i] != ' ') return std::nullopt;
    if (v > 32767) return std::nullopt;
    vals[nvals++] = static_cast<int>(sign * v);
  }
  if (nvals != 3) return std::nullopt;
  return Counts{static_cast<int16_t>(vals[0]), static_cast<int16_t>(vals[1]),
                static_cast<int16_t>(vals[2])};
}

namespace {
bool printable(uint8_t b) {
  return b >= 0x20 && b <= 0x7E;
}
// The device's reply lines (the command table's texts), each without its CR.
bool is_reply_text(std::string_view t) {
  static constexpr std::string_view kFixed[] = {
      reply::kOk,         reply::kWriteOff,   reply::kReenter,     reply::kBinaryOn,
      reply::kAsciiOn,    reply::kZeroOn,     reply::kZeroOff,     reply::kAverageOn,
      reply::kAverageOff, reply::kSetResetOn, reply::kSetResetOff, reply::kSet,
      reply::kReset,      reply::kBaud19200,  reply::kBaud9600};
  for (auto f : kFixed)
    if (t == f) return true;
  // "ID= nn"
  return t.size() == 6 && t.substr(0, 4) == "ID= " &&
         std::isdigit(static_cast<unsigned char>(t[4])) &&
         std::isdigit(static_cast<unsigned char>(t[5]));
}
}  // namespace

bool Decoder::frame_plausible(size_t at) const {
  if (buf_[at + 6] != kCR) return false;
  for (int k = 0; k < 3; ++k) {
    const auto v = static_cast<int16_t>((buf_[at + 2 * k] << 8) | buf_[at + 2 * k + 1]);
    if (std::abs(static_cast<int>(v)) > kMaxCounts) return false;
  }
  return true;
}

// A frame to lock onto: in rhythm with its CR, and not a piece of text. Text ending in CR can line
// up with the rhythm ("CII ON" of "ASCII ON", "ID= 00"); a frame is text only where the byte
// before it continues a line, or where its six bytes are one of the device's own reply lines. A
// frame of printable bytes after a line end (the stream's first frame, +2 G = "u0u0u0") is a frame.
bool Decoder::frame_candidate(size_t at) const {
  if (!frame_plausible(at)) return false;
  // A frame's last bytes and a short reply line after it ("..ZH ZL CR" "RST" CR) make a window
  // in rhythm too: a line end inside the candidate followed by a reply text is no frame.
  for (size_t j = at; j + 1 < at + kBinaryFrameBytes - 1; ++j)
    if (buf_[j] == kCR &&
        is_reply_text(std::string_view(reinterpret_cast<const char*>(buf_.data()) + j + 1,
                                       at + kBinaryFrameBytes - 2 - j)))
      return false;
  bool text = true;
  for (int k = 0; k < 6 && text; ++k) text = printable(buf_[at + k]);
  if (!text) return true;
  const bool line_start = at == 0 ? after_line_end_ : (buf_[at - 1] == kCR || buf_[at - 1] == '\n');
  if (!line_start) return false;
  return !is_reply_text(
      std::string_view(reinterpret_cast<const char*>(buf_.data()) + at, kBinaryFrameBytes - 1));
}

// Bytes of a reply line (text + CR) at `at`, as the device interleaves them with its stream (the
// reply to a set/reset pulse): 0 when there is none.
size_t Decoder::reply_line_at(size_t at) const {
  const size_t end = std::min(buf_.size(), at + 16);
  for (size_t i = at; i < end; ++i) {
    if (buf_[i] == kCR) {
      const std::string_view t(reinterpret_cast<const char*>(buf_.data()) + at, i - at);
      return is_reply_text(t) ? i - at + 1 : 0;
    }
    if (!printable(buf_[i])) return 0;
  }
  return 0;
}

void Decoder::feed(const uint8_t* data, size_t n, std::vector<DecodedSample>& out) {
  stats_.bytes += n;
  buf_.insert(buf_.end(), data, data + n);
  if (format_ == Format::kBinary)
    feed_binary(out);
  else
    feed_ascii(out);
}

void Decoder::feed_binary(std::vector<DecodedSample>& out) {
  constexpr size_t F = kBinaryFrameBytes;
  size_t pos = 0;
  for (;;) {
    if (locked_) {
      if (buf_.size() - pos < F) break;
      if (frame_plausible(pos)) {
        const uint8_t* b = buf_.data() + pos;
        Counts c{static_cast<int16_t>((b[0] << 8) | b[1]), static_cast<int16_t>((b[2] << 8) | b[3]),
                 static_cast<int16_t>((b[4] << 8) | b[5])};
        pos += F;
        out.push_back({c, buf_start_ + pos, stats_.lines_skipped});
        ++stats_.frames;
        continue;
      }
      if (const size_t r = reply_line_at(pos)) {  // a reply between two frames: skipped
        if (buf_.size() - pos < r + F) break;
        ++stats_.lines_skipped;
        stats_.dropped_bytes += r;
        pos += r;
        continue;
      }
      if (buf_.size() - pos < 16 && buf_[buf_.size() - 1] != kCR) {
        // Perhaps a reply line still arriving: decide once more of it is here.
        bool text = true;
        for (size_t i = pos; i < buf_.size() && text; ++i) text = printable(buf_[i]);
        if (text) break;
      }
      locked_ = false;  // torn frame: search the rhythm again from the next byte
      ++stats_.resyncs;
    }
    // Unlocked: three plausible frames in a row at some offset 0..6 re-establish the rhythm.
    if (buf_.size() - pos < 3 * F) break;
    bool found = false;
    for (size_t k = 0; k < F && buf_.size() - pos - k >= 3 * F; ++k) {
      if (frame_candidate(pos + k) && frame_candidate(pos + k + F) &&
          frame_candidate(pos + k + 2 * F)) {
        stats_.dropped_bytes += k;
        pos += k;
        locked_ = true;
        found = true;
        break;
      }
    }
    if (!found) {
      ++stats_.dropped_bytes;
      ++pos;
    }
  }
  if (pos > 0) after_line_end_ = buf_[pos - 1] == kCR || buf_[pos - 1] == '\n';
  buf_.erase(buf_.begin(), buf_.begin() + static_cast<long>(pos));
  buf_start_ += pos;
}

void Decoder::feed_ascii(std::vector<DecodedSample>& out) {
  size_t pos = 0;
  for (;;) {
    auto it = std::find_if(buf_.begin() + static_cast<long>(pos), buf_.end(),
                           [](uint8_t b) { return b == kCR || b == '\n'; });
    if (it == buf_.end()) {
      if (buf_.size() - pos > kMaxLine) {  // no line end in sight: garbage, keep the tail only
        stats_.dropped_bytes += buf_.size() - pos - kMaxLine;
        pos = buf_.size() - kMaxLine;
        ++stats_.resyncs;
      }
      break;
    }
    const size_t end = static_cast<size_t>(it - buf_.begin());
    std::string line(buf_.begin() + static_cast<long>(pos), it);
    const size_t consumed = end + 1 - pos;
    pos = end + 1;
    if (line.empty()) {  // the LF of a CR LF pair
      stats_.dropped_bytes += consumed;
      continue;
    }
    if (auto c = parse_ascii_sample(line)) {
      out.push_back({*c, buf_start_ + pos, stats_.lines_skipped});
      ++stats_.frames;
    } else {
      ++stats_.lines_skipped;
      stats_.dropped_bytes += consumed;
    }
  }
  buf_.erase(buf_.begin(), buf_.begin() + static_cast<long>(pos));
  buf_start_ += pos;
}

// ---------------------------------------------------------------- driver

Driver::Driver(const std::string& device_path, int baud, core::Clock& clock, RawSink raw)
    : clock_(clock),
      port_(std::make_shared<core::SerialPort>(device_path, baud, &clock)),
      raw_(std::move(raw)),
      baud_(baud) {}

Driver::Driver(std::shared_ptr<core::SerialPort> port, int device_id, core::Clock& clock,
               RawSink raw)
    : clock_(clock), port_(std::move(port)), raw_(std::move(raw)), id_(device_id) {
  baud_ = 0;  // the line's, not this unit's to change
}

std::string Driver::prefix() const {
  char p[8];
  std::snprintf(p, sizeof p, "*%02d", id_);
  return p;
}

void Driver::configure_polled(Format format, double rate_hz) {
  const std::string answer = command(cmd::kQueryId);
  int id = -1;
  if (std::sscanf(answer.c_str(), reply::kIdFormat, &id) != 1 || id != id_)
    throw DeviceError("HMR2300R on " + port_->path() + ": device ID " + std::to_string(id_) +
                      " answered '" + answer + "' to its ID query");
  write_command(format == Format::kBinary ? cmd::kBinary : cmd::kAscii,
                format == Format::kBinary ? reply::kBinaryOn : reply::kAsciiOn);
  changed_ = true;
  decoder_ = Decoder(format);
  poll_rate_hz_ = rate_hz;
}

void Driver::start_polled() {
  stream_start_ = received_;
  last_sample_t_s_ = clock_.now_s();
}

void Driver::poll_sample(double deadline_s, std::vector<TimedSample>& out) {
  port_->write(prefix() + cmd::kPoll + "\r");
  const size_t frame = decoder_.format() == Format::kBinary ? kBinaryFrameBytes : kAsciiFrameBytes;
  size_t got = 0;
  uint8_t b[64];
  std::vector<DecodedSample> dec;
  while (got < frame && clock_.now_s() < deadline_s) {
    double t_s = 0;
    const size_t n = read_some(b, std::min(sizeof b, frame - got), deadline_s, &t_s);
    if (n == 0) break;  // the deadline, or the poller told to stop
    got += n;
    dec.clear();
    decoder_.feed(b, n, dec);
    if (!dec.empty()) last_sample_t_s_ = t_s;
    stamp_chunk(dec, t_s, poll_rate_hz_, out);
  }
}

size_t Driver::read_some(uint8_t* buf, size_t n, double deadline_s, double* t_s) {
  const size_t got = port_->read_until(buf, n, deadline_s);
  const double t = clock_.now_s();
  if (got && raw_) raw_(buf, got, t);  // the capture and the samples carry the same receipt time
  if (t_s) *t_s = t;
  received_ += got;
  return got;
}

void stamp_chunk(const std::vector<DecodedSample>& dec, double t_s, double rate_hz,
                 std::vector<TimedSample>& out) {
  // Samples in one chunk arrived back to back: spread them back from the receipt time at the rate.
  const double period_s = 1.0 / rate_hz;
  for (size_t i = 0; i < dec.size(); ++i)
    out.push_back({t_s - static_cast<double>(dec.size() - 1 - i) * period_s, dec[i].counts});
}

void Driver::drain(double max_s) {
  // Quiet for longer than one frame takes (an ASCII frame, the longer, at this rate) and a
  // turnaround: nothing the unit sent before is still on its way.
  const int baud = baud_ ? baud_ : 9600;
  const double quiet_s = static_cast<double>(kAsciiFrameBytes) * 10.0 / baud + 0.005;
  const double give_up = clock_.now_s() + max_s;
  uint8_t b[256];
  pending_.clear();
  while (clock_.now_s() < give_up) {
    const double until = std::min(give_up, clock_.now_s() + quiet_s);
    if (read_some(b, sizeof b, until, nullptr) == 0) return;
  }
}

std::string Driver::read_line(double deadline_s) {
  std::string line;
  uint8_t b[64];
  for (;;) {
    while (!pending_.empty()) {
      const char c = pending_.front();
      pending_.erase(0, 1);
      if (c == '\r' || c == '\n') {
        // A sample line still in flight is no reply (ASCII output just stopped).
        if (!line.empty() && !parse_ascii_sample(line)) return line;
        line.clear();
      } else if (line.size() < 128) {
        line += c;
      }
    }
    if (clock_.now_s() >= deadline_s) return "";
    const size_t n = read_some(b, sizeof b, deadline_s, nullptr);
    if (n == 0) return "";  // the deadline, or the thread told to stop
    pending_.append(reinterpret_cast<const char*>(b), n);
  }
}

std::string Driver::command(const std::string& cmd, int timeout_ms) {
  if (streaming_) {  // samples sent before ESC would read as the reply
    drain();
    streaming_ = false;
  }
  const std::string p = prefix();
  port_->write(p + cmd + "\r");
  const std::string line = read_line(clock_.now_s() + timeout_ms / 1000.0);
  if (line.empty())
    throw DeviceError("HMR2300R on " + port_->path() + ": no reply to '" + p + cmd + "' within " +
                      std::to_string(timeout_ms) + " ms");
  return line;
}

int Driver::identify() {
  // The unit keeps the rate it was last set to (9600 or 19200): try the port's, then the other.
  const int first = baud_, other = baud_ == 19200 ? 9600 : 19200;
  for (const int baud : {first, other}) {
    if (baud != baud_) {
      port_->set_baud(baud);
      baud_ = baud;
    }
    port_->write(std::string(1, static_cast<char>(kEsc)));  // stop any continuous output
    drain();                                                // what it was sending still arrives
    id_ = 99;
    std::string answer;
    try {
      answer = command(cmd::kQueryId, 300);
    } catch (const DeviceError&) {
      continue;  // silence (or garbage without a CR) at this rate
    }
    int id = -1;
    if (std::sscanf(answer.c_str(), reply::kIdFormat, &id) == 1 && id >= 0 && id <= 98) {
      id_ = id;
      if (!found_baud_) found_baud_ = baud;
      return id;
    }
    if (baud == other)
      throw DeviceError("HMR2300R on " + port_->path() + ": unexpected ID reply '" + answer + "'");
  }
  throw DeviceError("HMR2300R on " + port_->path() + ": no reply to '*99ID=' at " +
                    std::to_string(first) + " or " + std::to_string(other) + " baud");
}

std::string Driver::write_command(const std::string& cmd, const std::string& want) {
  const std::string we = command(cmd::kWriteEnable);
  if (we != reply::kOk)
    throw DeviceError("HMR2300R on " + port_->path() + ": write enable answered '" + we + "'");
  const std::string r = command(cmd);
  if (!want.empty() && r != want) {
    const std::string why = r == reply::kWriteOff  ? " (write enable was not accepted)"
                            : r == reply::kReenter ? " (the device did not understand the command)"
                                                   : "";
    throw DeviceError("HMR2300R on " + port_->path() + ": '" + cmd + "' answered '" + r +
                      "', expected '" + want + "'" + why);
  }
  return r;
}

std::optional<int> parse_baud_reply(const std::string& line) {
  if (line.rfind("BAUD", 0) != 0) return std::nullopt;
  std::string digits;
  for (size_t i = 4; i < line.size(); ++i) {
    const char c = line[i];
    if (std::isdigit(static_cast<unsigned char>(c)))
      digits += c;
    else if (!(c == ' ' || c == '=' || c == '_' || (c == ',' && !digits.empty())))
      return std::nullopt;
  }
  if (digits == "9600") return 9600;
  if (digits == "19200") return 19200;
  return std::nullopt;
}

void Driver::set_baud(int baud) {
  if (baud != 9600 && baud != 19200)
    throw DeviceError("HMR2300R: " + std::to_string(baud) + " baud is not offered (9600 or 19200)");
  if (baud == baud_) return;
  // "OK" at the old rate; then both ends move, the unit says its new rate, an ID query proves it.
  write_command(baud == 19200 ? cmd::kBaud19200 : cmd::kBaud9600, reply::kOk);
  changed_ = true;
  port_->set_baud(baud);
  const int old = baud_;
  baud_ = baud;
  const std::string said = read_line(clock_.now_s() + 0.3);
  drain();  // the line may have come while the port still ran at the old rate: garbage
  const auto told = parse_baud_reply(said);
  if (told && *told != baud)
    throw DeviceError("HMR2300R on " + port_->path() + ": after !BR it says '" + said + "'");
  const std::string answer = command(cmd::kQueryId);
  if (answer.rfind(cmd::kQueryId, 0) != 0)
    throw DeviceError("HMR2300R on " + port_->path() + ": at " + std::to_string(baud) +
                      " baud after !BR (from " + std::to_string(old) + ") the ID query answered '" +
                      answer + "'");
}

void Driver::configure(Format format, int rate_hz) {
  if (std::find(kRatesHz.begin(), kRatesHz.end(), rate_hz) == kRatesHz.end())
    throw DeviceError(
        "HMR2300R: sample rate " + std::to_string(rate_hz) +
        " Hz is not one the device offers (10, 20, 25, 30, 40, 50, 60, 100, 123, 154)");
  // The datasheet's highest rates sent intact: ASCII 30/s at 9600 baud, 50/s at 19200; binary
  // 100/s at 9600, 154/s at 19200.
  const int max_9600 = format == Format::kBinary ? 100 : 30;
  const int max_19200 = format == Format::kBinary ? 154 : 50;
  if (rate_hz > max_19200)
    throw DeviceError("HMR2300R: " + std::string(format_name(format)) + " output at " +
                      std::to_string(rate_hz) + " Hz is more than 19200 baud carries intact (" +
                      std::to_string(max_19200) + " Hz)");
  if (rate_hz > max_9600) set_baud(19200);
  write_command(format == Format::kBinary ? cmd::kBinary : cmd::kAscii,
                format == Format::kBinary ? reply::kBinaryOn : reply::kAsciiOn);
  write_command(cmd::kRatePrefix + std::to_string(rate_hz), reply::kOk);
  changed_ = true;
  decoder_ = Decoder(format);
  rate_hz_ = rate_hz;
}

void Driver::set_reset() {
  port_->write(prefix() + cmd::kSetResetPulse + "\r");
  if (streaming_) {
    // Its reply comes within the stream, where the decoder skips it: the three samples after it
    // are the ones not valid (those already on the line when it was sent are good).
    pulse_pending_ = true;
    pulse_lines_ = decoder_.stats().lines_skipped;
    pulse_wait_ = 20;
    return;
  }
  discard_ = 3;  // the first three samples after a set/reset pulse are not valid
  const std::string r = read_line(clock_.now_s() + 0.5);
  if (r != reply::kSet && r != reply::kReset)
    throw DeviceError("HMR2300R on " + port_->path() + ": set/reset pulse answered '" + r +
                      "', expected SET or RST");
}

Counts Driver::read_one() {
  if (streaming_) {
    drain();
    streaming_ = false;
  }
  port_->write(prefix() + cmd::kPoll + "\r");
  // One sample, outside the stream: a binary frame is exactly 7 bytes ending in CR (too short
  // to lock the stream decoder's rhythm), an ASCII one a line.
  const size_t want = decoder_.format() == Format::kBinary ? kBinaryFrameBytes : kAsciiFrameBytes;
  std::string got;
  uint8_t b[64];
  const double deadline = clock_.now_s() + 0.5;
  while (clock_.now_s() < deadline && got.size() < want) {
    const size_t n = read_some(b, std::min(sizeof b, want - got.size()), deadline, nullptr);
    got.append(reinterpret_cast<const char*>(b), n);
  }
  if (got.size() == want && static_cast<uint8_t>(got.back()) == kCR) {
    if (decoder_.format() == Format::kBinary) {
      const auto* u = reinterpret_cast<const uint8_t*>(got.data());
      return {static_cast<int16_t>((u[0] << 8) | u[1]), static_cast<int16_t>((u[2] << 8) | u[3]),
              static_cast<int16_t>((u[4] << 8) | u[5])};
    }
    if (auto c = parse_ascii_sample(got.substr(0, got.size() - 1))) return *c;
  }
  throw DeviceError("HMR2300R on " + port_->path() + ": no valid sample in reply to '" + prefix() +
                    "P' (" + std::to_string(got.size()) + " bytes)");
}

void Driver::set_id(int id) {
  if (id < 0 || id > 98) throw DeviceError("HMR2300R: device IDs are 00..98");
  char text[16];
  std::snprintf(text, sizeof text, "%s%02d", cmd::kSetIdPrefix, id);
  write_command(text, reply::kOk);
  id_ = id;
}

void Driver::set_zero(bool on) {
  write_command(on ? cmd::kZeroOn : cmd::kZeroOff, on ? reply::kZeroOn : reply::kZeroOff);
  changed_ = true;
}
void Driver::set_averaging(bool on) {
  write_command(on ? cmd::kAverageOn : cmd::kAverageOff,
                on ? reply::kAverageOn : reply::kAverageOff);
  changed_ = true;
}
void Driver::set_auto_set_reset(bool on) {
  write_command(on ? cmd::kSetResetOn : cmd::kSetResetOff,
                on ? reply::kSetResetOn : reply::kSetResetOff);
  changed_ = true;
}
void Driver::restore_defaults() {
  write_command(cmd::kDefaults, reply::kOk);
  changed_ = true;
}
void Driver::store_settings() {
  write_command(cmd::kStore, reply::kOk);
}

void Driver::reload_stored_settings() {
  write_command(cmd::kRestore, reply::kOk);  // the reply at the old rate; then the stored one
  changed_ = false;
  const int back = found_baud_ ? found_baud_ : baud_;
  if (baud_ && back != baud_) {
    port_->set_baud(back);
    baud_ = back;
  }
  drain();
  if (baud_) identify();  // at `back`, or at the other rate if it was stored so
}

void Driver::release() noexcept {
  try {
    if (changed_) reload_stored_settings();
  } catch (...) {  // teardown: a unit that went away is the run's error already
  }
}

std::string Driver::query_settings() {
  return command(cmd::kQuery);
}
std::string Driver::software_version() {
  return command(cmd::kSoftwareVersion);
}
std::string Driver::hardware_version() {
  return command(cmd::kHardwareVersion);
}

std::string Driver::serial_number() {
  const std::string r = command(cmd::kSerial);
  if (r.rfind("SER#", 0) != 0)
    throw DeviceError("HMR2300R on " + port_->path() + ": serial number query answered '" + r +
                      "'");
  std::string sn = r.substr(4);
  sn.erase(0, sn.find_first_not_of(' '));
  return sn;
}

void Driver::start_continuous() {
  pending_.clear();
  stream_start_ = received_;
  port_->write(prefix() + cmd::kContinuous + "\r");
  streaming_ = true;
  last_sample_t_s_ = clock_.now_s();
}

void Driver::stop() {
  try {
    port_->write(std::string(1, static_cast<char>(kEsc)));
  } catch (...) {
  }
}

double Driver::seconds_since_last_sample() const {
  return clock_.now_s() - last_sample_t_s_;
}

void Driver::poll(int timeout_ms, std::vector<TimedSample>& out) {
  poll_until(clock_.now_s() + timeout_ms / 1000.0, out);
}

void Driver::poll_until(double deadline_s, std::vector<TimedSample>& out) {
  uint8_t b[4096];
  double t_s = 0;
  const size_t n = read_some(b, sizeof b, deadline_s, &t_s);
  if (!n) return;
  std::vector<DecodedSample> dec;
  decoder_.feed(b, n, dec);
  if (!dec.empty()) last_sample_t_s_ = t_s;
  if (discard_ == 0 && !pulse_pending_) return stamp_chunk(dec, t_s, rate_hz_, out);
  // Settling after a set/reset pulse: the three samples after its reply are not valid.
  std::vector<DecodedSample> keep;
  for (const auto& d : dec) {
    if (pulse_pending_ && (d.lines_before > pulse_lines_ || --pulse_wait_ < 0)) {
      pulse_pending_ = false;
      discard_ = 3;
    }
    if (discard_ > 0) {
      --discard_;
      ++discarded_;
    } else {
      keep.push_back(d);
    }
  }
  // Receipt times as the whole chunk's: the kept samples keep their places in it.
  std::vector<TimedSample> stamped;
  stamp_chunk(dec, t_s, rate_hz_, stamped);
  for (size_t i = 0, k = 0; i < dec.size() && k < keep.size(); ++i)
    if (dec[i].end_offset == keep[k].end_offset) out.push_back(stamped[i]), ++k;
}

// ---------------------------------------------------------------- command table

// The datasheet's command table, row by row (Honeywell HMR2300 datasheet, "HMR2300 Commands"; its
// "_" read as a space). Replies "a|b" are two lines; "(none)" sends nothing; "(sample)" a reading.
const std::array<CommandRow, 31> kCommandTable = {{
    {"WE", false, "OK"},                       // write enable, for the next command only
    {"A", true, "ASCII ON"},                   // output format: ASCII
    {"B", true, "BINARY ON"},                  // output format: binary
    {"R=nnn", true, "OK"},                     // sample rate 10..154
    {"TN", true, "S/R ON"},                    // set/reset pulses on
    {"TF", true, "S/R OFF"},                   // set/reset pulses off
    {"T", true, "S/R ON|S/R OFF"},             // toggle: the new state
    {"ID=nn", true, "OK"},                     // device ID 00..98
    {"ID=", false, "ID= nn"},                  // query the device ID
    {"!BR=F", true, "OK|BAUD= 19,200"},        // 19200 baud: OK at the old rate, then the new
    {"!BR=S", true, "OK|BAUD= 9600"},          // 9600 baud
    {"ZN", true, "ZERO ON"},                   // zero reading: this field becomes zero
    {"ZF", true, "ZERO OFF"},                  // zero reading off
    {"ZR", true, "ZERO ON|ZERO OFF"},          // toggle
    {"VN", true, "AVG ON"},                    // averaging on
    {"VF", true, "AVG OFF"},                   // averaging off
    {"V", true, "AVG ON|AVG OFF"},             // toggle
    {"Y", true, "OK"},                         // (not modelled beyond its reply)
    {"N", true, "OK"},                         //
    {"D", true, "OK"},                         // factory settings (volatile until SP)
    {"RST", true, "OK"},                       // reload the settings stored in EEPROM
    {"SP", true, "OK"},                        // store the settings in EEPROM
    {"P", false, "(sample)"},                  // one reading
    {"C", false, "(none)"},                    // continuous output (ESC stops it)
    {"]S", false, "SET"},                      // a set pulse
    {"]R", false, "RST"},                      // a reset pulse
    {"]", false, "SET|RST"},                   // set and reset pulses alternate
    {"Q", false, "(settings, 62..72 bytes)"},  // query the settings
    {"#", false, "SER# serial"},               // serial number
    {"F", false, "(software version)"},        // software version
    {"H", false, "(hardware version)"},        // hardware version
}};

// ---------------------------------------------------------------- simulator

Simulator::Simulator(core::Clock& clock, FieldFn field, Config config, core::SharedLine* line)
    : clock_(clock),
      field_(std::move(field)),
      cfg_(std::move(config)),
      cur_{cfg_.format, cfg_.rate_hz, cfg_.baud},
      stored_(cur_),
      shared_(line),
      noise_state_(cfg_.seed) {
  if (line)
    line->attach([this](const uint8_t* b, size_t n, int baud) { hear(b, n, baud); });
  else
    pty_ = std::make_unique<core::PtyPair>(&clock);
  // A 128-byte transmit buffer (a settings reply, 72 bytes, fits whole).
  tx_ = std::make_unique<core::UartTx>(
      clock, "hmr2300r uart", cur_.baud, 128,
      [this](const std::string& b, int baud, double start_s, int done_tag) {
        to_line(b, baud, start_s);
        if (done_tag == kSampleTag) samples_sent_.fetch_add(1);  // its last byte is on the line
      });
}

Simulator::Simulator(core::Clock& clock, FieldFn field, Config config)
    : Simulator(clock, std::move(field), std::move(config), nullptr) {}

Simulator::Simulator(core::Clock& clock, FieldFn field, Config config, core::SharedLine& line)
    : Simulator(clock, std::move(field), std::move(config), &line) {}

Simulator::~Simulator() {
  stop();
}

void Simulator::start() {
  output_ = std::make_unique<core::Timer>(clock_, "hmr2300r output", [this] { emit(); });
  running_ = true;
  // On a shared line the line's own thread hands each unit what it hears.
  if (!shared_) thread_ = core::Thread(clock_, "hmr2300r simulator", [this] { run(); });
}

void Simulator::stop() {
  {
    std::lock_guard<std::mutex> g(m_);  // a shared line's thread may be handing it bytes
    running_ = false;
  }
  thread_.join();
  output_.reset();
  if (tx_) tx_->stop();
}

void Simulator::to_line(const std::string& bytes, int baud, double start_s) {
  if (!running_) return;
  // As the far end receives it at its line rate (garbage when the rates disagree).
  if (shared_)
    shared_->transmit(bytes, baud, start_s);
  else
    pty_->write_all(pty_->as_received(bytes, baud), running_);
}

void Simulator::reply(const std::string& text, double at_s) {
  tx_->send(text + "\r", at_s);
}

Counts Simulator::sample(double t_s) {
  std::array<double, 3> f = field_(t_s);
  if (pulse_bad_ > 0) {  // settling after a set/reset pulse: not a valid reading
    for (auto& v : f) v += 0.25;
    --pulse_bad_;
  }
  Counts c = counts_from_gauss(f);
  if (cur_.averaging) {  // the simulator's averaging: the mean of this and the previous reading
    const Counts now = c;
    c.x = static_cast<int16_t>((c.x + prev_.x) / 2);
    c.y = static_cast<int16_t>((c.y + prev_.y) / 2);
    c.z = static_cast<int16_t>((c.z + prev_.z) / 2);
    prev_ = now;
  }
  if (cur_.zero) {
    c.x = static_cast<int16_t>(std::clamp(c.x - zero_.x, -kMaxCounts, kMaxCounts));
    c.y = static_cast<int16_t>(std::clamp(c.y - zero_.y, -kMaxCounts, kMaxCounts));
    c.z = static_cast<int16_t>(std::clamp(c.z - zero_.z, -kMaxCounts, kMaxCounts));
  }
  return c;
}

// The Q reply: the datasheet gives its length (62..72 bytes) and not its layout; this one names
// each setting as its own command's reply does, two spaces apart, the rate in three places.
std::string Simulator::query_text() const {
  char b[128];
  std::snprintf(b, sizeof b, "%s  ID= %02d  %s  %s  %s  R=%4d  %s",
                cur_.format == Format::kBinary ? reply::kBinaryOn : reply::kAsciiOn, cfg_.device_id,
                cur_.baud == 19200 ? reply::kBaud19200 : reply::kBaud9600,
                cur_.zero ? reply::kZeroOn : reply::kZeroOff,
                cur_.averaging ? reply::kAverageOn : reply::kAverageOff, cur_.rate_hz,
                cur_.auto_set_reset ? reply::kSetResetOn : reply::kSetResetOff);
  return b;
}

void Simulator::handle_line(const std::string& raw_line, double at_s) {
  // "*ddCMD": dd is this unit's ID or 99 (all units); upper or lower case. at_s: when the reply
  // may begin (the command's CR plus the turnaround).
  if (raw_line.size() < 3 || raw_line[0] != '*') {
    reply(reply::kReenter, at_s);
    return;
  }
  const int id = std::atoi(raw_line.substr(1, 2).c_str());
  if (id != cfg_.device_id && id != 99) return;  // another unit's command
  std::string word = raw_line.substr(3);
  for (auto& ch : word) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  if (word.size() > 9) {  // the datasheet: 10 or more characters after '*' are not a command
    reply(reply::kReenter, at_s);
    return;
  }
  const bool we = write_enabled_;
  write_enabled_ = false;  // write enable holds for the next command only
  // A command that needs write enable: WE OFF without it.
  auto allowed = [&]() {
    if (!we) reply(reply::kWriteOff, at_s);
    return we;
  };
  auto on_off = [&](bool on, const char* yes, const char* no) { reply(on ? yes : no, at_s); };
  if (word == cmd::kWriteEnable) {
    write_enabled_ = true;
    reply(reply::kOk, at_s);
  } else if (word == cmd::kQueryId) {
    char buf[16];
    std::snprintf(buf, sizeof buf, reply::kIdFormat, cfg_.device_id);
    reply(buf, at_s);
  } else if (word.rfind(cmd::kSetIdPrefix, 0) == 0) {
    const int n = std::atoi(word.c_str() + 3);
    if (n < 0 || n > 98) {
      reply(reply::kReenter, at_s);
    } else if (allowed()) {
      cfg_.device_id = n;
      reply(reply::kOk, at_s);
    }
  } else if (word == cmd::kAscii || word == cmd::kBinary) {
    if (allowed()) {
      cur_.format = word == cmd::kBinary ? Format::kBinary : Format::kAscii;
      reply(word == cmd::kBinary ? reply::kBinaryOn : reply::kAsciiOn, at_s);
    }
  } else if (word.rfind(cmd::kRatePrefix, 0) == 0) {
    const int r = std::atoi(word.c_str() + 2);
    if (std::find(kRatesHz.begin(), kRatesHz.end(), r) == kRatesHz.end()) {
      reply(reply::kReenter, at_s);
    } else if (allowed()) {
      cur_.rate_hz = r;
      reply(reply::kOk, at_s);
    }
  } else if (word == cmd::kBaud19200 || word == cmd::kBaud9600) {
    if (allowed()) {  // OK at the old rate, then the new rate's line at the new rate
      reply(reply::kOk, at_s);
      cur_.baud = word == cmd::kBaud19200 ? 19200 : 9600;
      tx_->change_baud(cur_.baud);
      reply(cur_.baud == 19200 ? reply::kBaud19200 : reply::kBaud9600,
            tx_->idle_at_s() + kTurnaroundS);
    }
  } else if (word == cmd::kSetResetOn || word == cmd::kSetResetOff ||
             word == cmd::kSetResetToggle) {
    if (allowed()) {
      cur_.auto_set_reset =
          word == cmd::kSetResetOn || (word == cmd::kSetResetToggle && !cur_.auto_set_reset);
      on_off(cur_.auto_set_reset, reply::kSetResetOn, reply::kSetResetOff);
    }
  } else if (word == cmd::kZeroOn || word == cmd::kZeroReading || word == cmd::kZeroOff) {
    if (allowed()) {
      const bool on = word == cmd::kZeroOn || (word == cmd::kZeroReading && !cur_.zero);
      if (on) {  // this reading becomes zero
        cur_.zero = false;
        const bool avg = cur_.averaging;
        cur_.averaging = false;
        zero_ = sample(at_s);
        cur_.averaging = avg;
      }
      cur_.zero = on;
      on_off(on, reply::kZeroOn, reply::kZeroOff);
    }
  } else if (word == cmd::kAverageOn || word == cmd::kAverageOff || word == cmd::kAverageToggle) {
    if (allowed()) {
      cur_.averaging = word == cmd::kAverageOn || (word == cmd::kAverageToggle && !cur_.averaging);
      on_off(cur_.averaging, reply::kAverageOn, reply::kAverageOff);
    }
  } else if (word == "Y" || word == "N") {
    if (allowed()) reply(reply::kOk, at_s);  // not confirmed what these switch: only the reply
  } else if (word == cmd::kDefaults) {
    if (allowed()) {  // factory settings, volatile until SP; the line keeps its rate until then
      cur_ = Settings{Format::kAscii, kFactoryRateHz, cur_.baud};
      reply(reply::kOk, at_s);
    }
  } else if (word == cmd::kRestore) {
    if (allowed()) {  // OK at the old rate; then the stored settings, their rate too
      reply(reply::kOk, at_s);
      cur_ = stored_;
      if (cur_.baud != tx_->baud()) tx_->change_baud(cur_.baud);
    }
  } else if (word == cmd::kStore) {
    if (allowed()) {
      stored_ = cur_;
      reply(reply::kOk, at_s);
    }
  } else if (word == cmd::kContinuous) {
    continuous_ = true;
    stream_t0_s_ = at_s;
    sample_index_ = 0;
    next_sample_s_ = at_s;
    output_->arm(at_s);
  } else if (word == cmd::kPoll) {
    const Counts c = sample(at_s);
    tx_->send(cur_.format == Format::kBinary ? encode_binary(c) : encode_ascii(c), at_s,
              kSampleTag);
  } else if (word == cmd::kSetPulse || word == cmd::kResetPulse || word == cmd::kSetResetPulse) {
    const bool set = word == cmd::kSetPulse || (word == cmd::kSetResetPulse && next_pulse_set_);
    if (word == cmd::kSetResetPulse) next_pulse_set_ = !next_pulse_set_;
    pulse_bad_ = 3;  // the next three readings are not valid
    reply(set ? reply::kSet : reply::kReset, at_s);
  } else if (word == cmd::kSerial) {
    reply(reply::kSerialPrefix + cfg_.serial_number, at_s);
  } else if (word == cmd::kQuery) {
    reply(query_text(), at_s);
  } else if (word == cmd::kSoftwareVersion) {
    reply(cfg_.software_version, at_s);
  } else if (word == cmd::kHardwareVersion) {
    reply(cfg_.hardware_version, at_s);
  } else {
    reply(reply::kReenter, at_s);
  }
}

void Simulator::run() {
  uint8_t b[256];
  while (running_) {
    const size_t n = pty_->wait_read(clock_, b, sizeof b, core::kNever);
    if (n) hear(b, n, pty_->line_baud());
  }
}

void Simulator::hear(const uint8_t* b, size_t n, int line_baud) {
  std::lock_guard<std::mutex> g(m_);
  if (dead_ || !running_) return;  // a dead (or stopped) device hears nothing
  const double now = clock_.now_s();
  // A command reaches the device only when the driver's port runs at the device's rate.
  const int baud = tx_->baud();
  const bool heard = line_baud == baud || line_baud == 0;
  // The host's bytes cross the line at its rate: each is here a byte time after the last.
  const double byte_s = 10.0 / baud;
  rx_free_s_ = std::max(rx_free_s_, now);
  for (size_t i = 0; i < n && heard; ++i) {
    rx_free_s_ += byte_s;
    if (b[i] == kEsc) {
      continuous_ = false;  // what is already in the transmit buffer still goes out
      output_->disarm();
      line_text_.clear();
    } else if (b[i] == kCR) {
      handle_line(line_text_, rx_free_s_ + kTurnaroundS);
      line_text_.clear();
    } else if (b[i] == '\n') {
      // a terminal's CR LF: the LF is no part of the next command
    } else if (line_text_.size() < 64) {
      line_text_ += static_cast<char>(b[i]);
    }
  }
}

void Simulator::inject_dead(bool dead) {
  std::lock_guard<std::mutex> g(m_);
  dead_ = dead;
  // running_ says output_ is there: start() sets it after making it, stop() clears it (under m_)
  // before resetting it.
  if (dead || !continuous_ || !running_) return;
  // Back to life: continuous output resumes on its grid, nothing sent for the dead time.
  const double now = clock_.now_s();
  sample_index_ = static_cast<uint64_t>(std::ceil((now - stream_t0_s_) * cur_.rate_hz));
  next_sample_s_ = stream_t0_s_ + static_cast<double>(sample_index_) / cur_.rate_hz;
  output_->arm(next_sample_s_);
}

void Simulator::emit() {
  std::lock_guard<std::mutex> g(m_);
  if (!continuous_ || dead_ || !running_) return;
  // Samples fall on the device's own sample grid; each is sent if the UART has room for it.
  const double now = clock_.now_s();
  while (next_sample_s_ <= now) {
    const Counts c = sample(next_sample_s_);
    std::string frame = cur_.format == Format::kBinary ? encode_binary(c) : encode_ascii(c);
    if (cfg_.frame_error_rate > 0) {
      // splitmix64: a line error takes this frame's CR (the decoder drops the torn frame).
      uint64_t z = (noise_state_ += 0x9E3779B97F4A7C15ull);
      z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
      z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
      z ^= z >> 31;
      if (static_cast<double>(z >> 11) * 0x1.0p-53 < cfg_.frame_error_rate) frame.back() = '\x00';
    }
    if (!tx_->send(frame, next_sample_s_, kSampleTag)) samples_lost_.fetch_add(1);
    ++sample_index_;
    next_sample_s_ = stream_t0_s_ + static_cast<double>(sample_index_) / cur_.rate_hz;
  }
  output_->arm(next_sample_s_);
}

}  // namespace hilbench::sensors::hmr2300r
