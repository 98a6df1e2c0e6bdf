#include "hilbench/turntable/uri.hpp"

#include <stdexcept>

namespace hilbench::turntable {

namespace {
int to_int(const std::string& uri, const std::string& what, const std::string& v) {
  try {
    size_t used = 0;
    const int n = std::stoi(v, &used);
    if (used == v.size()) return n;
  } catch (...) {
  }
  throw std::invalid_argument("turntable URI '" + uri + "': bad " + what + " '" + v + "'");
}
}  // namespace

TurntableUri parse_turntable_uri(const std::string& uri) {
  TurntableUri u;
  u.text = uri;
  const auto sep = uri.find("://");
  if (sep == std::string::npos)
    throw std::invalid_argument("turntable URI '" + uri +
                                "': expected modbus-tcp://HOST:PORT?unit=N, "
                                "modbus-rtu:///dev/DEVICE?baud=B&parity=N&unit=N or "
                                "can://INTERFACE?nodes=1,2,3");
  u.scheme = uri.substr(0, sep);
  std::string rest = uri.substr(sep + 3);
  std::string query;
  if (auto q = rest.find('?'); q != std::string::npos) {
    query = rest.substr(q + 1);
    rest = rest.substr(0, q);
  }
  if (u.scheme == "modbus-tcp") {
    if (auto c = rest.rfind(':'); c != std::string::npos) {
      u.host = rest.substr(0, c);
      u.port = to_int(uri, "port", rest.substr(c + 1));
      if (u.port < 0 || u.port > 65535)
        throw std::invalid_argument("turntable URI '" + uri + "': port " + std::to_string(u.port) +
                                    " is outside 0-65535");
    } else {
      u.host = rest;
    }
    if (u.host.empty()) throw std::invalid_argument("turntable URI '" + uri + "': no host");
  } else if (u.scheme == "modbus-rtu") {
    u.device = rest;
    if (u.device.empty())
      throw std::invalid_argument("turntable URI '" + uri + "': no serial device");
  } else if (u.scheme == "can") {
    u.interface = rest;
    if (u.interface.empty() || u.interface.size() > 15 ||
        u.interface.find('/') != std::string::npos)
      throw std::invalid_argument("turntable URI '" + uri +
                                  "': expected can://INTERFACE (e.g. can0)");
  } else {
    throw std::invalid_argument("turntable URI '" + uri + "': unsupported scheme '" + u.scheme +
                                "' (supported: modbus-tcp, modbus-rtu, can)");
  }
  size_t pos = 0;
  while (pos < query.size()) {
    const auto amp = query.find('&', pos);
    const std::string kv =
        query.substr(pos, amp == std::string::npos ? std::string::npos : amp - pos);
    pos = amp == std::string::npos ? query.size() : amp + 1;
    const auto eq = kv.find('=');
    const std::string k = kv.substr(0, eq), v = eq == std::string::npos ? "" : kv.substr(eq + 1);
    if (k == "unit") {
      u.unit = to_int(uri, "unit", v);
      if (u.unit < 0 || u.unit > 247)
        throw std::invalid_argument("turntable URI '" + uri + "': unit must be 0..247");
    } else if (k == "nodes" && u.can()) {
      size_t at = 0;
      for (int a = 0; a < 3; ++a) {
        const auto comma = v.find(',', at);
        if ((a < 2) != (comma != std::string::npos))
          throw std::invalid_argument("turntable URI '" + uri +
                                      "': nodes needs three IDs, e.g. nodes=1,2,3");
        u.nodes[a] =
            to_int(uri, "node ID",
                   v.substr(at, comma == std::string::npos ? std::string::npos : comma - at));
        if (u.nodes[a] < 1 || u.nodes[a] > 127 || u.nodes[a] == 0x7F)
          throw std::invalid_argument("turntable URI '" + uri +
                                      "': node IDs are 1..126 (127 is the bench's own heartbeat)");
        at = comma + 1;
      }
      if (u.nodes[0] == u.nodes[1] || u.nodes[1] == u.nodes[2] || u.nodes[0] == u.nodes[2])
        throw std::invalid_argument("turntable URI '" + uri + "': node IDs must differ");
    } else if (k == "baud" && u.rtu()) {
      u.baud = to_int(uri, "baud", v);
    } else if (k == "parity" && u.rtu()) {
      if (v != "N" && v != "E" && v != "O")
        throw std::invalid_argument("turntable URI '" + uri + "': parity must be N, E or O");
      u.parity = v[0];
    } else {
      throw std::invalid_argument("turntable URI '" + uri + "': unknown option '" + k + "'");
    }
  }
  return u;
}

}  // namespace hilbench::turntable
