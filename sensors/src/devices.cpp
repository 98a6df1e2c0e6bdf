#include "hilbench/sensors/devices.hpp"

#include <algorithm>
#include <stdexcept>

#include "hilbench/sensors/hmr2300r.hpp"

namespace hilbench::sensors {

namespace {

// The device's counts as the seam's physical units.
void append_gauss(const std::vector<hmr2300r::TimedSample>& in, std::vector<MagSample>& out) {
  out.reserve(out.size() + in.size());
  for (const auto& s : in) out.push_back({s.t_s, hmr2300r::gauss_from_counts(s.counts)});
}

StreamStats stats_of(const hmr2300r::DecoderStats& d) {
  return {d.bytes, d.frames, d.dropped_bytes, d.resyncs, d.lines_skipped, 0};
}

class Hmr2300r final : public Magnetometer {
 public:
  Hmr2300r(const MagPort& port, core::Clock& clock, RawSink raw)
      : port_(port), driver_(port.device, port.baud, clock, std::move(raw)) {}
  std::string identify() override {
    driver_.identify();
    return driver_.serial_number();
  }
  void configure(const MagSettings& s) override {
    driver_.configure(hmr2300r::parse_format(s.format), s.rate_hz);
  }
  void start() override { driver_.start_continuous(); }
  void stop() noexcept override { driver_.stop(); }
  void release() noexcept override { driver_.release(); }
  void poll_until(double deadline_s, std::vector<MagSample>& out) override {
    got_.clear();
    driver_.poll_until(deadline_s, got_);
    append_gauss(got_, out);
  }
  int wait_fd() const override { return driver_.fd(); }
  void stop_listening() noexcept override { driver_.stop_listening(); }
  double last_sample_s() const override { return driver_.last_sample_s(); }
  StreamStats stats() const override { return stats_of(driver_.stats()); }
  uint64_t stream_start_offset() const override { return driver_.stream_start_offset(); }
  std::string describe() const override { return "HMR2300R on " + port_.device; }

 private:
  MagPort port_;
  hmr2300r::Driver driver_;
  std::vector<hmr2300r::TimedSample> got_;
};

// One poll of one unit: "*ddP" CR out, the unit's turnaround (about 2 ms, datasheet), one frame
// back, 10 bits a byte (8N1), and a byte time to turn the line around for the next request.
double hmr2300r_poll_time_s(hmr2300r::Format format, int baud) {
  const size_t reply = format == hmr2300r::Format::kBinary ? hmr2300r::kBinaryFrameBytes
                                                           : hmr2300r::kAsciiFrameBytes;
  return static_cast<double>(5 + reply + 1) * 10.0 / baud + hmr2300r::Simulator::kTurnaroundS;
}

class Hmr2300rLine final : public MagnetometerBus {
 public:
  Hmr2300rLine(const std::string& device, int baud, const std::vector<int>& ids, core::Clock& clock,
               std::vector<RawSink> raw)
      : device_(device),
        baud_(baud),
        port_(std::make_shared<core::SerialPort>(device, baud, &clock)) {
    for (size_t i = 0; i < ids.size(); ++i)
      units_.push_back(std::make_unique<hmr2300r::Driver>(port_, ids[i], clock,
                                                          i < raw.size() ? raw[i] : RawSink{}));
  }
  std::vector<std::string> identify() override {
    // Addressed by ID, never *99: every unit on the line would answer at once.
    std::vector<std::string> serials;
    for (auto& u : units_) serials.push_back(u->serial_number());
    return serials;
  }
  void configure(const MagSettings& s, double rate_hz) override {
    for (auto& u : units_) u->configure_polled(hmr2300r::parse_format(s.format), rate_hz);
    format_ = hmr2300r::parse_format(s.format);
  }
  void start() override {
    for (auto& u : units_) u->start_polled();
  }
  void poll(size_t i, double deadline_s, std::vector<MagSample>& out) override {
    got_.clear();
    units_.at(i)->poll_sample(deadline_s, got_);
    append_gauss(got_, out);
  }
  double poll_time_s() const override { return hmr2300r_poll_time_s(format_, baud_); }
  StreamStats stats(size_t i) const override { return stats_of(units_.at(i)->stats()); }
  uint64_t stream_start_offset(size_t i) const override {
    return units_.at(i)->stream_start_offset();
  }
  void release() noexcept override {
    for (auto& u : units_) u->release();
  }
  std::string describe() const override {
    return "RS-485 line " + device_ + " (" + std::to_string(units_.size()) + " HMR2300R)";
  }

 private:
  std::string device_;
  int baud_;
  std::shared_ptr<core::SerialPort> port_;
  std::vector<std::unique_ptr<hmr2300r::Driver>> units_;
  std::vector<hmr2300r::TimedSample> got_;
  hmr2300r::Format format_ = hmr2300r::Format::kBinary;
};

class Hmr2300rSim final : public SimulatedMagnetometer {
 public:
  Hmr2300rSim(core::Clock& clock, const MagSimConfig& c) : sim_(clock, c.field_gauss, config(c)) {}
  Hmr2300rSim(core::Clock& clock, const MagSimConfig& c, core::SharedLine& line)
      : sim_(clock, c.field_gauss, config(c), line) {}
  static hmr2300r::Simulator::Config config(const MagSimConfig& c) {
    hmr2300r::Simulator::Config k;
    k.device_id = c.device_id;
    k.serial_number = c.serial_number;
    k.format = hmr2300r::parse_format(c.format);
    k.rate_hz = c.rate_hz;
    k.baud = c.baud;
    k.frame_error_rate = c.frame_error_rate;
    k.seed = c.seed;
    return k;
  }
  void start() override { sim_.start(); }
  void stop() override { sim_.stop(); }
  std::string device_path() const override { return sim_.device_path(); }
  uint64_t samples_sent() const override { return sim_.samples_sent(); }
  void inject_dead(bool dead) override { sim_.inject_dead(dead); }

 private:
  hmr2300r::Simulator sim_;
};

std::string check_hmr2300r(const MagSettings& s) {
  if (s.format != "ascii" && s.format != "binary")
    return "format '" + s.format + "' is not ascii or binary";
  if (std::find(hmr2300r::kRatesHz.begin(), hmr2300r::kRatesHz.end(), s.rate_hz) ==
      hmr2300r::kRatesHz.end())
    return "rate_hz " + std::to_string(s.rate_hz) +
           " is not one the device offers (10, 20, 25, 30, 40, 50, 60, 100, 123, 154)";
  if (s.format == "ascii" && s.rate_hz > 50)
    return "ASCII output carries at most 50 samples/s at 19200 baud; use binary";
  return "";
}

class Bn250 final : public Gnss {
 public:
  Bn250(const std::string& device, int baud, core::Clock& clock, RawSink raw)
      : device_(device), driver_(device, baud, clock, std::move(raw)) {}
  void configure(const GnssSettings& s, std::vector<GnssFix>& during) override {
    // Where the receiver talks: this port's rate, else the one this profile sets (where a run of
    // it may have left the receiver), else every other.
    const int baud = s.baud ? s.baud : (s.rate_hz > 1 ? 115200 : driver_.baud());
    driver_.find_baud(during, {driver_.baud(), baud});
    identity_ = driver_.identify(during);
    // First the line's speed and protocols (CFG-PRT), then the output (CFG-MSG) and the rate
    // (CFG-RATE), each set whatever it was: gpsd, u-center or an earlier run may have left UBX
    // only or NMEA off. An M8's default NMEA set (~630 bytes an epoch) fits 9600 baud only at 1 Hz.
    driver_.set_baud(baud, during);
    if (s.output == "ubx")
      driver_.use_ubx(during);
    else
      driver_.use_nmea(during);
    driver_.configure_rate(s.rate_hz, during);
  }
  void poll_until(double deadline_s, std::vector<GnssFix>& out) override {
    driver_.poll_until(deadline_s, out);
  }
  void flush(std::vector<GnssFix>& out) override { driver_.flush(out); }
  int baud() const override { return driver_.baud(); }
  int wait_fd() const override { return driver_.fd(); }
  void stop_listening() noexcept override { driver_.stop_listening(); }
  StreamStats stats() const override {
    const auto& n = driver_.stats();
    return {n.bytes, n.fixes, n.dropped_bytes, 0, 0, n.bad_checksum};
  }
  std::string describe() const override { return "BN-250 on " + device_; }
  std::string identity() const override { return identity_; }
  void release() noexcept override { driver_.release(); }

 private:
  std::string device_;
  bn250::Driver driver_;
  std::string identity_;
};

const std::vector<MagnetometerModel>& mag_models() {
  static const std::vector<MagnetometerModel> models = {
      {"hmr2300r", "HMR2300R", check_hmr2300r,
       [](const MagPort& p, core::Clock& c, RawSink raw) -> std::unique_ptr<Magnetometer> {
         return std::make_unique<Hmr2300r>(p, c, std::move(raw));
       },
       [](const std::string& bytes, const std::vector<CaptureChunk>& chunks, uint64_t from,
          const MagSettings& s, StreamStats* stats) {
         hmr2300r::DecoderStats d;
         std::vector<MagSample> out;
         append_gauss(
             replay_hmr2300r(bytes, chunks, from, hmr2300r::parse_format(s.format), s.rate_hz, &d),
             out);
         if (stats) *stats = stats_of(d);
         return out;
       },
       [](core::Clock& c, const MagSimConfig& cfg) -> std::unique_ptr<SimulatedMagnetometer> {
         return std::make_unique<Hmr2300rSim>(c, cfg);
       },
       [](const std::string& dev, int baud, const std::vector<int>& ids, core::Clock& c,
          std::vector<RawSink> raw) -> std::unique_ptr<MagnetometerBus> {
         return std::make_unique<Hmr2300rLine>(dev, baud, ids, c, std::move(raw));
       },
       [](const MagSettings& s, int baud) {
         return hmr2300r_poll_time_s(hmr2300r::parse_format(s.format), baud);
       },
       [](core::Clock& c, const MagSimConfig& cfg,
          core::SharedLine& line) -> std::unique_ptr<SimulatedMagnetometer> {
         return std::make_unique<Hmr2300rSim>(c, cfg, line);
       }},
  };
  return models;
}

const std::vector<GnssModel>& gnss_models() {
  static const std::vector<GnssModel> models = {
      {"bn250", "BN-250",
       [](const std::string& dev, int baud, core::Clock& c, RawSink raw) -> std::unique_ptr<Gnss> {
         return std::make_unique<Bn250>(dev, baud, c, std::move(raw));
       },
       [](const std::string& bytes, const std::vector<CaptureChunk>& chunks, StreamStats* stats) {
         nmea::Stats p;
         auto out = replay_bn250(bytes, chunks, &p);
         if (stats) *stats = {p.bytes, out.size(), p.dropped_bytes, 0, 0, p.bad_checksum};
         return out;
       },
       [](core::Clock& c, const GnssSite& site, uint64_t seed) -> std::unique_ptr<SimulatedGnss> {
         return std::make_unique<bn250::Simulator>(c, site, 1, seed);
       }},
  };
  return models;
}

template <typename M>
const M* lookup(const std::vector<M>& models, const std::string& name) {
  for (const auto& m : models)
    if (m.name == name) return &m;
  return nullptr;
}

template <typename M>
const M& find_model(const std::vector<M>& models, const std::string& name, const char* what) {
  if (const M* m = lookup(models, name)) return *m;
  std::string known;
  for (const auto& m : models) known += (known.empty() ? "" : ", ") + m.name;
  throw std::invalid_argument(std::string("no ") + what + " model '" + name + "' (known: " + known +
                              ")");
}

}  // namespace

const MagnetometerModel& magnetometer_model(const std::string& name) {
  return find_model(mag_models(), name, "magnetometer");
}

const GnssModel& gnss_model(const std::string& name) {
  return find_model(gnss_models(), name, "GNSS");
}

bool is_magnetometer_model(const std::string& name) {
  return lookup(mag_models(), name) != nullptr;
}

std::string sensor_model_names() {
  std::string s;
  for (const auto& m : mag_models()) s += (s.empty() ? "" : ", ") + m.name;
  for (const auto& m : gnss_models()) s += (s.empty() ? "" : ", ") + m.name;
  return s;
}

bool is_gnss_model(const std::string& name) {
  return lookup(gnss_models(), name) != nullptr;
}

}  // namespace hilbench::sensors
