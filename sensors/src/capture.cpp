#include "hilbench/sensors/capture.hpp"

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"

namespace hilbench::sensors {

std::string read_capture_bytes(const std::string& path) {
  return core::read_file(path);
}

std::vector<CaptureChunk> read_capture_index(const std::string& path) {
  std::vector<CaptureChunk> chunks;
  std::ifstream in(path);
  if (path.empty() || !in) return {{0, 0.0}};
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line_no == 1 || line.empty()) continue;  // header
    CaptureChunk c{};
    char comma = 0;
    std::istringstream row(line);
    if (!(row >> c.offset >> comma >> c.t_s) || comma != ',' ||
        (!chunks.empty() && c.offset < chunks.back().offset))
      throw Error(path + ":" + std::to_string(line_no) +
                  ": expected 'offset,t_s' with offsets increasing");
    chunks.push_back(c);
  }
  if (chunks.empty()) chunks.push_back({0, 0.0});
  return chunks;
}

Capture read_run_capture(const std::string& bin_path) {
  std::string idx = bin_path;
  if (idx.size() > 4 && idx.compare(idx.size() - 4, 4, ".bin") == 0) idx.resize(idx.size() - 4);
  idx += ".idx.csv";
  Capture c{read_capture_bytes(bin_path), {}};
  std::ifstream probe(idx);
  if (!probe) throw Error(idx + ": missing (the index of " + bin_path + ")");
  c.chunks = read_capture_index(idx);
  const uint64_t size = c.bytes.size();
  auto bad = [&](const std::string& why) {
    return std::runtime_error(idx + " does not fit " + bin_path + ": " + why);
  };
  if (size == 0) return c;
  if (c.chunks.front().offset != 0) throw bad("the first chunk is not at byte 0");
  uint64_t longest = 0;
  for (size_t i = 0; i < c.chunks.size(); ++i) {
    const auto& k = c.chunks[i];
    if (k.offset > size)
      throw bad("offset " + std::to_string(k.offset) + " is beyond the capture's " +
                std::to_string(size) + " bytes");
    if (i > 0 && !(k.offset > c.chunks[i - 1].offset))
      throw bad("offset " + std::to_string(k.offset) + " repeats or goes back");
    if (i > 0 && k.t_s < c.chunks[i - 1].t_s)
      throw bad("time goes back at offset " + std::to_string(k.offset));
    if (i > 0) longest = std::max(longest, k.offset - c.chunks[i - 1].offset);
  }
  // A read is at most a few kB; an index cut short leaves the rest of the capture on its last row.
  const uint64_t tail = size - c.chunks.back().offset;
  if (tail > std::max<uint64_t>(16 * longest, 4096))
    throw bad(std::to_string(tail) + " bytes after the last row (offset " +
              std::to_string(c.chunks.back().offset) +
              ") have no receipt time: the index was cut short");
  return c;
}

namespace {
// Calls f(begin, end, t_s) for each chunk's byte range, clipped to [from, size).
template <typename F>
void for_each_chunk(const std::string& bytes, const std::vector<CaptureChunk>& chunks,
                    uint64_t from, F&& f) {
  for (size_t i = 0; i < chunks.size(); ++i) {
    uint64_t b = chunks[i].offset;
    uint64_t e = i + 1 < chunks.size() ? chunks[i + 1].offset : bytes.size();
    e = std::min<uint64_t>(e, bytes.size());
    b = std::max(b, from);
    if (b < e)
      f(reinterpret_cast<const uint8_t*>(bytes.data()) + b, static_cast<size_t>(e - b),
        chunks[i].t_s);
  }
}
}  // namespace

std::vector<hmr2300r::TimedSample> replay_hmr2300r(const std::string& bytes,
                                                   const std::vector<CaptureChunk>& chunks,
                                                   uint64_t from_offset, hmr2300r::Format format,
                                                   double rate_hz, hmr2300r::DecoderStats* stats) {
  hmr2300r::Decoder dec(format);
  std::vector<hmr2300r::TimedSample> out;
  std::vector<hmr2300r::DecodedSample> got;
  for_each_chunk(bytes, chunks, from_offset, [&](const uint8_t* p, size_t n, double t_s) {
    got.clear();
    dec.feed(p, n, got);
    hmr2300r::stamp_chunk(got, t_s, rate_hz, out);
  });
  if (stats) *stats = dec.stats();
  return out;
}

std::vector<GnssFix> replay_bn250(const std::string& bytes, const std::vector<CaptureChunk>& chunks,
                                  nmea::Stats* stats, ubx::Stats* ubx) {
  ubx::StreamParser parser;
  std::vector<GnssFix> out;
  for_each_chunk(bytes, chunks, 0,
                 [&](const uint8_t* p, size_t n, double t_s) { parser.feed(p, n, t_s, out); });
  parser.flush(out);
  if (stats) *stats = parser.nmea_stats();
  if (ubx) *ubx = parser.ubx_stats();
  return out;
}

hmr2300r::Format detect_hmr2300r_format(const std::string& bytes) {
  const auto* p = reinterpret_cast<const uint8_t*>(bytes.data());
  const size_t n = std::min<size_t>(bytes.size(), 4096);
  std::vector<hmr2300r::DecodedSample> a, b;
  hmr2300r::Decoder bin(hmr2300r::Format::kBinary), asc(hmr2300r::Format::kAscii);
  bin.feed(p, n, a);
  asc.feed(p, n, b);
  // An ASCII sample is 4x longer: compare decoded bytes, not counts.
  return a.size() * hmr2300r::kBinaryFrameBytes > b.size() * hmr2300r::kAsciiFrameBytes
             ? hmr2300r::Format::kBinary
             : hmr2300r::Format::kAscii;
}

}  // namespace hilbench::sensors
