// Decoder throughput as a multiple of the fastest line rate each stream can arrive at (issue 5's
// target: >= 1000x): HMR2300R binary and ASCII at 19200 baud (1920 bytes/s), BN-250 NMEA and UBX at
// 921600 baud (92160 bytes/s). Baseline beside them: memcpy of the same bytes, the floor of any
// pass over them. Counter x_line_rate = bytes decoded per second / line bytes per second.
#include <benchmark/benchmark.h>

#include <cstring>
#include <fstream>
#include <string>

#include "hilbench/app/paths.hpp"
#include "hilbench/sensors/bn250.hpp"
#include "hilbench/sensors/hmr2300r.hpp"

using namespace hilbench::sensors;

namespace {

std::string hmr_stream(hmr2300r::Format f) {
  std::string s;
  for (int i = 0; i < 20000; ++i) {
    const hmr2300r::Counts c{static_cast<int16_t>(i % 30000 - 15000),
                             static_cast<int16_t>((i * 7) % 30000 - 15000),
                             static_cast<int16_t>((i * 13) % 30000 - 15000)};
    s += f == hmr2300r::Format::kBinary ? hmr2300r::encode_binary(c) : hmr2300r::encode_ascii(c);
  }
  return s;
}

std::string nmea_stream() {
  std::string s;
  bn250::Site site;
  for (int i = 0; i < 2000; ++i) s += bn250::epoch_sentences(site, i * 0.1);
  return s;
}

std::string ubx_stream() {
  std::string s;
  bn250::Site site;
  for (int i = 0; i < 5000; ++i) s += ubx::frame(0x01, 0x07, bn250::nav_pvt_payload(site, i * 0.1));
  return s;
}

void report(benchmark::State& st, size_t bytes, double line_bytes_per_s) {
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations() * bytes));
  st.counters["x_line_rate"] = benchmark::Counter(static_cast<double>(bytes) / line_bytes_per_s,
                                                  benchmark::Counter::kIsIterationInvariantRate);
}

void BM_Hmr2300rBinary(benchmark::State& st) {
  const std::string s = hmr_stream(hmr2300r::Format::kBinary);
  std::vector<hmr2300r::DecodedSample> out;
  for (auto _ : st) {
    hmr2300r::Decoder d(hmr2300r::Format::kBinary);
    out.clear();
    d.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), out);
    benchmark::DoNotOptimize(out.data());
  }
  report(st, s.size(), 1920.0);
}
BENCHMARK(BM_Hmr2300rBinary);

void BM_Hmr2300rAscii(benchmark::State& st) {
  const std::string s = hmr_stream(hmr2300r::Format::kAscii);
  std::vector<hmr2300r::DecodedSample> out;
  for (auto _ : st) {
    hmr2300r::Decoder d(hmr2300r::Format::kAscii);
    out.clear();
    // Chunks as a serial read delivers them.
    for (size_t at = 0; at < s.size(); at += 256)
      d.feed(reinterpret_cast<const uint8_t*>(s.data()) + at, std::min<size_t>(256, s.size() - at),
             out);
    benchmark::DoNotOptimize(out.data());
  }
  report(st, s.size(), 1920.0);
}
BENCHMARK(BM_Hmr2300rAscii);

// The GNSS parser over a stream in serial-read-sized chunks.
void decode_gnss(benchmark::State& st, const std::string& s) {
  std::vector<bn250::Fix> out;
  for (auto _ : st) {
    ubx::StreamParser p;
    out.clear();
    for (size_t at = 0; at < s.size(); at += 256)
      p.feed(reinterpret_cast<const uint8_t*>(s.data()) + at, std::min<size_t>(256, s.size() - at),
             0, out);
    benchmark::DoNotOptimize(out.data());
  }
  report(st, s.size(), 92160.0);
}

void BM_Bn250Nmea(benchmark::State& st) {
  decode_gnss(st, nmea_stream());
}
BENCHMARK(BM_Bn250Nmea);

void BM_Bn250Ubx(benchmark::State& st) {
  decode_gnss(st, ubx_stream());
}
BENCHMARK(BM_Bn250Ubx);

// Baseline: copying the NMEA stream once.
void BM_CopyBaseline(benchmark::State& st) {
  const std::string s = nmea_stream();
  std::string dst(s.size(), '\0');
  for (auto _ : st) {
    std::memcpy(dst.data(), s.data(), s.size());
    benchmark::DoNotOptimize(dst.data());
    benchmark::ClobberMemory();
  }
  report(st, s.size(), 92160.0);
}
BENCHMARK(BM_CopyBaseline);

}  // namespace

BENCHMARK_MAIN();
