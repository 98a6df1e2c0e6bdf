#pragma once
// A station file: what one bench is made of, for hardware runs (`hilbench run PROFILE
// --station-config FILE`) instead of one flag per device; with --sim, the station's ID and its
// places for units, which the simulated units must fit. YAML, validated like profiles: every error
// names file:line and the field.
//
//   station: line3-bench-a              # the record's station ID
//   turntable: modbus-tcp://192.168.10.20:502?unit=1
//   table_config: ../tables/example.yaml  # the table's limits (relative to this file)
//   magnetometers:                      # 1..8 units: on a serial port of their own, or
//     - {port: /dev/ttyUSB0, model: hmr2300r, baud: 19200}
//     - {bus: /dev/ttyUSB1, device_id: 3}  # on a shared RS-485 line, by device ID (polled)
//   gnss: {port: /dev/ttyUSB2, model: bn250, baud: 9600}
//   database: postgresql://db.line3/hilbench  # optional: the results database (docs/records.md)
#include <string>
#include <vector>

#include "hilbench/sensors/devices.hpp"

namespace hilbench::bench {

struct StationMagnetometer {
  std::string model = "hmr2300r";
  sensors::MagPort port;
  int line = 0;
};

struct StationFile {
  std::string file;
  std::string station;
  std::string turntable_uri;
  std::string table_config;  // absolute path
  std::vector<StationMagnetometer> magnetometers;
  std::string gnss_model = "bn250", gnss_port;
  int gnss_baud = 9600;
  std::string typed_id =
      "serial";  // what an operator's typed or scanned value is: serial | fixture
  std::string
      database;  // the results database (a path made absolute, or a URI); empty: the default
};

/// Reads and validates a station file; throws ProfileError("file:line: ...").
StationFile load_station_file(const std::string& path);

}  // namespace hilbench::bench
