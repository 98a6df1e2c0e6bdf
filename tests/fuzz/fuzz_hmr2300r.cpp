// libFuzzer target: the HMR2300R stream decoders (binary and ASCII) on arbitrary bytes, fed in
// arbitrary chunks. Nothing may crash, hang or grow without bound; every byte is accounted for.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "hilbench/sensors/hmr2300r.hpp"

using namespace hilbench::sensors::hmr2300r;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const size_t chunk = 1 + data[0] % 64;  // the first byte picks the read size
  for (Format f : {Format::kBinary, Format::kAscii}) {
    Decoder d(f);
    std::vector<DecodedSample> out;
    for (size_t i = 1; i < size; i += chunk) d.feed(data + i, std::min(chunk, size - i), out);
    const auto& s = d.stats();
    // Accounting: decoded frames plus dropped bytes never exceed what came in.
    const size_t frame = f == Format::kBinary ? kBinaryFrameBytes : 1;
    if (s.bytes != size - 1 || s.frames * frame + s.dropped_bytes > s.bytes) std::abort();
    for (const auto& o : out)
      if (o.end_offset > s.bytes) std::abort();
  }
  return 0;
}
