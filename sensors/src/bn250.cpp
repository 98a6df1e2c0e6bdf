#include "hilbench/sensors/bn250.hpp"

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

namespace hilbench::sensors::bn250 {

Driver::Driver(const std::string& device_path, int baud, core::Clock& clock, RawSink raw)
    : clock_(clock),
      port_(device_path, baud, &clock),
      raw_(std::move(raw)),
      baud_(baud),
      opened_baud_(baud) {}

void Driver::send_cfg(uint8_t id, const std::string& payload, const std::string& what,
                      std::vector<Fix>& out) {
  const uint64_t before = parser_.last_ack().seq;
  port_.write(ubx::frame(ubx::kClsCfg, id, payload));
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
    port_.write(ubx::frame(ubx::kClsMon, ubx::kMonVer, ""));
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
  port_.write(ubx::frame(ubx::kClsMon, ubx::kMonVer, ""));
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
  port_.write(ubx::frame(ubx::kClsCfg, ubx::kCfgPrt, std::string(1, '\x01')));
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
