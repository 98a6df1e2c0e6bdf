// libFuzzer target: the UBX payload decoders (NAV-PVT, NAV-SOL, NAV-POSLLH, ACK/NAK, CFG-PRT).
// Input: class, id, payload; the frame is built with a correct checksum so that every input
// reaches the decoders (random bytes almost never pass the Fletcher checksum).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "hilbench/sensors/ubx.hpp"

using namespace hilbench::sensors;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 3 || size > 2000) return 0;
  const size_t chunk = 1 + data[0] % 32;
  const std::string frame =
      ubx::frame(data[1], data[2], std::string(reinterpret_cast<const char*>(data + 3), size - 3));
  ubx::StreamParser p;
  std::vector<GnssFix> out;
  const auto* f = reinterpret_cast<const uint8_t*>(frame.data());
  for (size_t i = 0; i < frame.size(); i += chunk)
    p.feed(f + i, std::min(chunk, frame.size() - i), 0.0, out);
  p.flush(out);
  for (const auto& fx : out) {
    if (std::isfinite(fx.lat_deg) && std::abs(fx.lat_deg) > 91) std::abort();  // any NAV message
    if (fx.time_utc.size() > 64) std::abort();
  }
  return 0;
}
