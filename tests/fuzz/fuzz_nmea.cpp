// libFuzzer target: the GNSS stream parser (NMEA and UBX) on arbitrary bytes in arbitrary chunks.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "hilbench/sensors/ubx.hpp"

using namespace hilbench::sensors;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const size_t chunk = 1 + data[0] % 64;
  ubx::StreamParser p;  // NMEA and UBX mixed, as on the wire
  std::vector<GnssFix> out;
  for (size_t i = 1; i < size; i += chunk) p.feed(data + i, std::min(chunk, size - i), 0.0, out);
  if (p.nmea_stats().bytes > size - 1) std::abort();
  for (const auto& f : out)  // a fix reports what it parsed or NaN, never garbage ranges
    if (std::isfinite(f.lat_deg) && std::abs(f.lat_deg) > 91) std::abort();
  return 0;
}
