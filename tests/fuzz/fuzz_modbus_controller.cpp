// libFuzzer target: the simulated controller's request handling. The input is a PDU given a valid
// MBAP header (first byte even) or a whole frame as it came (odd), so both the registers' meaning
// and the framing are explored. A reply is a Modbus TCP frame that echoes the transaction.
#include <cstdlib>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/turntable/sim.hpp"

using namespace hilbench;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // Time stands still (no participant ever waits): each request meets the same table, and no
  // request pays for simulating the motion since the last.
  static core::LockstepClock clock;
  static turntable::SimulatedTable table(turntable::default_table_limits(), clock);
  static turntable::ModbusTableServer server(table);
  if (size < 1) return 0;
  std::vector<uint8_t> frame;
  if (data[0] & 1) {
    frame.assign(data + 1, data + size);
  } else {
    const size_t pdu = size - 1;
    if (pdu < 1 || pdu > 253) return 0;
    const size_t length = pdu + 1;  // unit ID + PDU
    frame = {0x12, 0x34, 0, 0, static_cast<uint8_t>(length >> 8), static_cast<uint8_t>(length), 1};
    frame.insert(frame.end(), data + 1, data + size);
  }
  const auto reply = server.answer(frame);
  if (!reply.empty() && (reply.size() < 9 || reply[0] != frame[0] || reply[1] != frame[1]))
    std::abort();
  return 0;
}
