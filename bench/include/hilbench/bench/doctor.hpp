#pragma once
// `hilbench doctor`: a station checked before a shift, in seconds, without moving anything. Each
// check says ok, warn or fail, what it found and, when it is not ok, what to do.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace hilbench::bench {

struct DoctorOptions {
  std::string station_config;      // the station file (its devices, limits, database)
  std::vector<std::string> units;  // the serials expected on the bench, in the file's order
  std::string db;                  // the results database ("" : none to check)
  std::string runs_dir = "runs";   // where run folders go: its free space
  std::string profiles_dir;        // the longest of these sizes the space needed
  double gnss_wait_s = 10;         // how long the receiver may take to give a fix with its time
};

struct DoctorCheck {
  std::string name;    // "port /dev/ttyUSB0", "magnetometer /dev/ttyUSB0", "turntable", ...
  std::string status;  // ok | warn | fail
  std::string found;   // what was seen
  std::string todo;    // what to do (not ok)
};

/// Runs every check in order; a device whose lock or port fails is not opened further.
std::vector<DoctorCheck> run_doctor(const DoctorOptions& o);

nlohmann::json doctor_json(const std::vector<DoctorCheck>& checks);

}  // namespace hilbench::bench
