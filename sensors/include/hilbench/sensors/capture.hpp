#pragma once
// Raw captures: the exact bytes read from a port (NAME.bin) and the chunk index beside it
// (NAME.idx.csv: `offset,t_s`, the receipt time of each read). Replaying a capture chunk by chunk
// through the same decoder and the same time-stamping rule gives exactly the samples the live run
// logged.
#include <cstdint>
#include <string>
#include <vector>

#include "hilbench/sensors/hmr2300r.hpp"
#include "hilbench/sensors/ubx.hpp"

namespace hilbench::sensors {

struct CaptureChunk {
  uint64_t offset;
  double t_s;
};

/// Reads a capture's bytes; throws std::runtime_error naming the file.
std::string read_capture_bytes(const std::string& bin_path);
/// Reads a chunk index; an empty path or a missing file gives one chunk at t = 0 (a capture from
/// elsewhere). Bad rows are errors naming the file and line.
std::vector<CaptureChunk> read_capture_index(const std::string& idx_path);
/// A run's capture and its index, checked against each other: the index starts at byte 0, its
/// offsets rise and stay within the capture, its times never go back, and it covers the capture
/// (no stretch at the end far longer than any chunk before it: an index cut short would stamp
/// what follows with one time). Throws naming both files and what is wrong.
struct Capture {
  std::string bytes;
  std::vector<CaptureChunk> chunks;
};
Capture read_run_capture(const std::string& bin_path);

/// The HMR2300R samples a capture holds from byte `from_offset` on (the stream start).
std::vector<hmr2300r::TimedSample> replay_hmr2300r(const std::string& bytes,
                                                   const std::vector<CaptureChunk>& chunks,
                                                   uint64_t from_offset, hmr2300r::Format format,
                                                   double rate_hz, hmr2300r::DecoderStats* stats);
/// The BN-250 fixes a capture holds (NMEA, UBX or both mixed).
std::vector<GnssFix> replay_bn250(const std::string& bytes, const std::vector<CaptureChunk>& chunks,
                                  nmea::Stats* stats, ubx::Stats* ubx = nullptr);

/// Guesses an HMR2300R capture's format: binary when the 7-byte CR rhythm decodes more samples.
hmr2300r::Format detect_hmr2300r_format(const std::string& bytes);

}  // namespace hilbench::sensors
