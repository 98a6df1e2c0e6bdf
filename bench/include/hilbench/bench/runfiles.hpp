#pragma once
// The run folder's decoded files, written the same way by a live run and by a re-analysis from the
// raw captures, so both give the same numbers.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilbench/core/csv.hpp"
#include "hilbench/sensors/devices.hpp"

namespace hilbench::bench {

struct GnssSite;

/// A unit's mag.csv (sample times fitted to the device's grid, receipt times beside) and
/// truth.csv (the table's angles at each sample, from `table` as table.csv has it) in dir. Returns
/// mag.csv's table as written (rounded as in the file).
core::Table write_mag_files(const std::string& dir, const std::vector<sensors::MagSample>& mag,
                            double rate_hz, const core::Table& table);
/// gnss.csv: one row per fix.
void write_gnss_file(const std::string& dir, const std::vector<sensors::GnssFix>& fixes);

/// The site of gnss.csv: its first valid fix; throws naming the file when it has no date.
GnssSite read_gnss_site(const std::string& gnss_csv);
/// The same from fixes in memory, rounded as gnss.csv writes them (so both give the same field).
GnssSite site_of_fixes(const std::vector<sensors::bn250::Fix>& fixes);

/// A JSON file's document; throws naming the file and what is wrong with it (cannot open, empty,
/// not JSON at byte N).
nlohmann::json load_json_file(const std::string& path);

/// `hilbench analyze`: decodes run_dir's raw captures again (chunk by chunk, at their receipt
/// times), takes its table.csv, and writes mag.csv, gnss.csv, truth.csv, calibration.json,
/// filtered.csv and results.json into out_dir (created; never an existing folder). Returns
/// results.json's document.
nlohmann::json reanalyze(const std::string& run_dir, const std::string& out_dir);

}  // namespace hilbench::bench
