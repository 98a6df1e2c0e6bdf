#pragma once
// Turntable URIs, one form for every wire:
//   modbus-tcp://HOST:PORT?unit=N
//   modbus-rtu:///dev/ttyUSB0?baud=115200&parity=N&unit=N   (parity N, E or O; 8 data bits, 1 stop
//   bit)
//   can://vcan0?nodes=1,2,3   (SocketCAN interface; CiA 402 node IDs of roll, pitch, yaw)
#include <array>
#include <string>

namespace hilbench::turntable {

struct TurntableUri {
  std::string scheme;  // modbus-tcp | modbus-rtu | can
  std::string host;    // tcp
  int port = 502;      // tcp
  std::string device;  // rtu: serial device path
  int baud = 19200;    // rtu
  char parity = 'N';   // rtu
  int unit = 1;
  std::string interface;              // can
  std::array<int, 3> nodes{1, 2, 3};  // can: node IDs of axes 0..2
  std::string text;
  bool rtu() const { return scheme == "modbus-rtu"; }
  bool can() const { return scheme == "can"; }
};

/// Parses a URI; throws std::invalid_argument naming the URI and what is wrong with it.
TurntableUri parse_turntable_uri(const std::string& uri);

}  // namespace hilbench::turntable
