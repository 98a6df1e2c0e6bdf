// hilbench decode: a raw capture into CSV.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>

#include "command.hpp"
#include "hilbench/analysis/metrics.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/sensors/capture.hpp"

namespace hilbench::cli {

namespace {

// What a run's manifest recorded of an HMR2300R capture: where its stream starts (the
// configuration replies come first) and the unit's sample rate (the capture's folder's manifest,
// or for one unit of several, the run folder's entry for that unit).
struct Recorded {
  std::optional<uint64_t> stream_start;
  double rate_hz = 0;
};
Recorded recorded_capture(const fs::path& capture, fs::path& manifest) {
  Recorded r;
  fs::path unit = capture.parent_path().parent_path();
  for (fs::path dir = unit; !dir.empty() && dir != dir.root_path(); dir = dir.parent_path()) {
    manifest = dir / "manifest.json";
    if (!fs::exists(manifest)) continue;
    const auto man = nlohmann::json::parse(std::ifstream(manifest), nullptr, false);
    if (man.is_discarded()) return r;
    const std::string rel = fs::relative(unit, dir).lexically_normal().string();
    for (const auto& u : man.value("units", nlohmann::json::array()))
      if (u.value("dir", "") == rel && u.contains("raw")) {
        r.stream_start = u["raw"].value("stream_start_offset", uint64_t{0});
        r.rate_hz = u.value("rate_hz", 0.0);
        return r;
      }
    if (man.contains("raw") && man["raw"].contains("hmr2300r"))
      r.stream_start = man["raw"]["hmr2300r"].value("stream_start_offset", uint64_t{0});
    return r;
  }
  return r;
}

// The CSV whole, or an error: a full disk must not leave a short file behind an exit status of 0.
int finish(std::ofstream& o, const std::string& out) {
  o.close();
  if (!o) throw core::io_error(out, "write failed");
  return 0;
}

int cmd_decode(const std::string& sensor, const std::string& format, const std::string& in,
               const std::string& out, long long skip, double rate_hz, bool force) {
  refuse_to_overwrite(out, force);
  const std::string bytes = sensors::read_capture_bytes(in);
  std::string idx = in;
  if (idx.size() > 4 && idx.substr(idx.size() - 4) == ".bin") idx = idx.substr(0, idx.size() - 4);
  idx += ".idx.csv";
  const auto chunks = sensors::read_capture_index(fs::exists(idx) ? idx : "");
  std::ofstream o(out);
  if (!o) throw Error(out + ": cannot write");
  o << std::setprecision(10);
  if (sensor == "hmr2300r") {
    const auto fmt = format.empty() ? sensors::detect_hmr2300r_format(bytes)
                                    : sensors::hmr2300r::parse_format(format);
    sensors::hmr2300r::DecoderStats st;
    // Rate only spreads samples within a read chunk; 154/s is the binary maximum.
    // A run's capture starts with the configuration replies: decode from the stream start its
    // manifest recorded (garbage before a stream can itself look like a frame in rhythm).
    uint64_t from = skip >= 0 ? static_cast<uint64_t>(skip) : 0;
    fs::path man;
    const Recorded rec = recorded_capture(fs::absolute(in), man);
    if (skip < 0 && rec.stream_start) {
      from = *rec.stream_start;
      std::fprintf(stderr, "decoding from byte %llu, the stream start recorded in %s\n",
                   static_cast<unsigned long long>(from), man.c_str());
    }
    const auto samples = sensors::replay_hmr2300r(bytes, chunks, from, fmt, 154, &st);
    // t_s: each sample's place on the device's sample grid, as in a run's mag.csv; that needs
    // the rate (given, or the run's); without it t_s is the receipt time.
    if (rate_hz <= 0) rate_hz = rec.rate_hz;
    std::vector<double> t_rx;
    for (const auto& smp : samples) t_rx.push_back(smp.t_s);
    const auto t_s = rate_hz > 0 ? analysis::grid_sample_times(t_rx, rate_hz) : t_rx;
    if (rate_hz <= 0)
      std::fprintf(stderr, "no sample rate (--rate-hz, or a run's manifest): t_s is t_rx_s\n");
    o << "t_s,t_rx_s,x_counts,y_counts,z_counts,x_gauss,y_gauss,z_gauss\n";
    // Times and fields as a run's mag.csv writes them, so that the two compare equal.
    char b[400];
    auto put = [&](double v, int decimals, char sep) {
      o.write(b, app::format_cell(b, sizeof b, v, decimals) - b).put(sep);
    };
    for (size_t i = 0; i < samples.size(); ++i) {
      const auto& smp = samples[i];
      const auto g = sensors::hmr2300r::gauss_from_counts(smp.counts);
      put(t_s[i], bench::kTimeDecimals, ','), put(smp.t_s, bench::kTimeDecimals, ',');
      o << smp.counts.x << ',' << smp.counts.y << ',' << smp.counts.z << ',';
      put(g[0], bench::kGaussDecimals, ','), put(g[1], bench::kGaussDecimals, ',');
      put(g[2], bench::kGaussDecimals, '\n');
    }
    std::fprintf(stderr,
                 "HMR2300R %s: %llu bytes read, %llu samples decoded, %llu bytes dropped (%llu "
                 "resyncs, %llu lines "
                 "that were no sample, e.g. command replies)\n",
                 sensors::hmr2300r::format_name(fmt), static_cast<unsigned long long>(st.bytes),
                 static_cast<unsigned long long>(st.frames),
                 static_cast<unsigned long long>(st.dropped_bytes),
                 static_cast<unsigned long long>(st.resyncs),
                 static_cast<unsigned long long>(st.lines_skipped));
    return finish(o, out);
  }
  sensors::nmea::Stats st;
  sensors::ubx::Stats ust;
  const auto fixes = sensors::replay_bn250(bytes, chunks, &st, &ust);
  o << "t_s,t_rx_s,time_utc,lat_deg,lon_deg,alt_msl_m,alt_hae_m,speed_mps,course_deg,vn_mps,ve_mps,"
       "vd_"
       "mps,fix,num_sats,fix_type,sats_in_view,hdop,vdop,pdop\n";
  auto cell = [&](double v) {
    if (std::isfinite(v)) o << v;
    o << ',';
  };
  for (const auto& f : fixes) {
    o << f.t_s << ',' << f.t_s << ',' << f.time_utc << ',';  // a fix's time is its receipt
    cell(f.lat_deg), cell(f.lon_deg), cell(f.alt_msl_m), cell(f.alt_hae_m()), cell(f.speed_mps),
        cell(f.course_deg);
    // NED velocity: UBX reports it; from NMEA, speed over ground and course (no vertical speed).
    const double c = f.course_deg * M_PI / 180;
    if (std::isfinite(f.vn_mps))
      cell(f.vn_mps), cell(f.ve_mps), cell(f.vd_mps);
    else
      cell(f.speed_mps * std::cos(c)), cell(f.speed_mps * std::sin(c)), o << ',';
    o << f.fix_quality << ',' << f.num_sats << ',';
    if (f.fix_type) o << f.fix_type;
    o << ',';
    if (f.sats_in_view) o << f.sats_in_view;
    o << ',';
    cell(f.hdop), cell(f.vdop);
    if (std::isfinite(f.pdop)) o << f.pdop;
    o << '\n';
  }
  std::fprintf(
      stderr,
      "BN-250: %llu bytes read, %llu sentences with a good checksum (%s), %llu bad checksums (not "
      "used), %llu malformed (not used), %llu of types not used, %llu bytes outside sentences, "
      "%llu fixes\n",
      static_cast<unsigned long long>(st.bytes), static_cast<unsigned long long>(st.sentences),
      st.summary().c_str(), static_cast<unsigned long long>(st.bad_checksum),
      static_cast<unsigned long long>(st.malformed), static_cast<unsigned long long>(st.unknown),
      static_cast<unsigned long long>(st.dropped_bytes), static_cast<unsigned long long>(st.fixes));
  if (ust.frames + ust.bad_checksum + ust.too_long)
    std::fprintf(
        stderr,
        "UBX: %llu frames with a good checksum (%llu NAV-PVT, %llu NAV-POSLLH, %llu ACK, %llu NAK, "
        "%llu other), "
        "%llu bad checksums, %llu false syncs\n",
        static_cast<unsigned long long>(ust.frames), static_cast<unsigned long long>(ust.nav_pvt),
        static_cast<unsigned long long>(ust.nav_posllh), static_cast<unsigned long long>(ust.ack),
        static_cast<unsigned long long>(ust.nak), static_cast<unsigned long long>(ust.other),
        static_cast<unsigned long long>(ust.bad_checksum),
        static_cast<unsigned long long>(ust.too_long));
  return finish(o, out);
}

class DecodeCommand final : public Command {
 public:
  explicit DecodeCommand(CLI::App& app)
      : Command(app, "decode", "Decode a raw capture (a run's raw/*.bin) into CSV") {
    sub_.add_option("--sensor", sensor_, "hmr2300r | bn250")
        ->required()
        ->check(CLI::IsMember({"hmr2300r", "bn250"}));
    sub_.add_option("--format", format_, "HMR2300R: ascii | binary (default: detected)")
        ->check(CLI::IsMember({"ascii", "binary"}));
    sub_.add_option("--input", in_,
                    "Raw capture; its receipt times are read from the .idx.csv beside it if "
                    "present")
        ->required()
        ->check(CLI::ExistingFile);
    sub_.add_option("--output", out_, "CSV to write")->required();
    sub_.add_flag("--force", force_, "Replace --output if it exists");
    sub_.add_option("--rate-hz", rate_hz_,
                    "HMR2300R: the sample rate for t_s (default: the run's, from its manifest)")
        ->check(finite_non_negative());
    sub_.add_option("--skip", skip_,
                    "HMR2300R: start at this byte (default: the stream start from the run's "
                    "manifest, else 0)")
        ->check(CLI::NonNegativeNumber);
  }
  int run() override { return cmd_decode(sensor_, format_, in_, out_, skip_, rate_hz_, force_); }

 private:
  std::string sensor_, format_, in_, out_;
  long long skip_ = -1;
  double rate_hz_ = 0;
  bool force_ = false;
};

}  // namespace

std::unique_ptr<Command> add_decode(CLI::App& app) {
  return std::make_unique<DecodeCommand>(app);
}

}  // namespace hilbench::cli
