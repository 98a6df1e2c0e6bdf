#pragma once
// The run folder's decoded files, written the same way by a live run and by a re-analysis from the
// raw captures, so both give the same numbers.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilbench/core/csv.hpp"
#include "hilbench/sensors/bn250.hpp"
#include "hilbench/sensors/hmr2300r.hpp"

namespace hilbench::bench {

/// mag.csv (sample times on the device's grid, receipt times beside), truth.csv (table angles at
/// each magnetometer sample, from `table` as in table.csv) and gnss.csv.
void write_sensor_files(const std::string& dir,
                        const std::vector<sensors::hmr2300r::TimedSample>& mag, double rate_hz,
                        const core::Table& table, const std::vector<sensors::bn250::Fix>& fixes);

/// `hilbench analyze`: decodes run_dir's raw captures again (chunk by chunk, at their receipt
/// times), takes its table.csv, and writes mag.csv, gnss.csv, truth.csv, calibration.json,
/// filtered.csv and results.json into out_dir (created; never an existing folder). Returns
/// results.json's document.
nlohmann::json reanalyze(const std::string& run_dir, const std::string& out_dir);

}  // namespace hilbench::bench
