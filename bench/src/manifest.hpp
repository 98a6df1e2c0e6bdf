// manifest.json as a value the run's stages fill in: what the run is (prepare), where it runs
// (connect), its units (configure_sensors), where each capture is (logging), what was counted
// (the files) and how it ended (record). Written by to_json() alone, the one place that knows the
// one-unit layout's copies at the top level (tools have always read them there).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace hilbench::bench {

struct Manifest {
  /// A raw capture: its file (relative to the unit's or run's folder) and its size so far.
  struct Capture {
    std::string file;
    uint64_t bytes = 0;
    std::optional<uint64_t> stream_start_offset;  // where the sample stream begins (a magnetometer)
  };
  struct Unit {
    std::string serial, model;
    std::string dir;  // "." for the one unit of a run, else units/<serial>
    double rate_hz = 0;
    std::optional<int> line_device_id;  // polled by its ID on a shared line
    std::optional<Capture> raw;         // from the start of logging
    nlohmann::json counts;              // from when the files are written (null before)
    std::string failure;                // what ended this unit alone
    nlohmann::json to_json() const;
  };

  // prepare
  std::string run_uuid;
  int schema_version = 0;
  std::string code_version;
  std::string profile_file, profile_name, profile_sha256;
  bool simulated = true;
  uint64_t seed = 0;
  std::string unit, station, operator_name;
  nlohmann::json host;      // what is about the host, not the run: differs between identical runs
  std::string verify_with;  // absolute, or empty
  bool gzip = false;
  std::string outcome = "RUNNING";
  std::optional<std::string> reason;  // once it ended
  // connect
  std::string station_config, table_config;                 // empty: none
  std::optional<std::string> sim_config;                    // --sim: the simulated world's file
  std::optional<std::array<double, 3>> gnss_truth_ned_mps;  // --sim: the receiver's motion
  nlohmann::json clock;                                     // --sim: lockstep or wall
  // configure_sensors
  std::optional<std::vector<Unit>> units;  // absent until the units are identified (all of them)
  std::string mag_model, mag_format;
  int mag_rate_hz = 0;
  std::string fixture_id;  // a typed ID that is not the unit's serial
  struct GnssSettings {
    int rate_hz = 0, baud = 0;
    std::string output;
  };
  std::string gnss_model;
  std::optional<GnssSettings> gnss;  // once the receiver is configured
  // logging
  std::optional<Capture> gnss_raw;
  // the files
  std::optional<double> simulated_seconds;
  nlohmann::json counts;  // the run's own (GNSS, table); null until the files are written

  /// The run's counts as manifest.json has them: its own, and the one unit's beside them.
  nlohmann::json counts_json() const;
  nlohmann::json to_json() const;
};

}  // namespace hilbench::bench
