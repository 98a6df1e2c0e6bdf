#pragma once
// The report's page, apart from its plots (report.hpp renders those with VTK): what a run's or a
// unit's results say, as HTML an engineer reads.
#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>
#include <vector>

namespace hilbench::bench {

/// dir/report.html of one run or unit: verdict and reason, the record (unit, station, code
/// version...), measurements with limit, margin, outcome and meaning, every calibration fit, and
/// the plots `pngs` (relative to dir) with their captions, or why there are none.
void write_report_page(const std::filesystem::path& dir, const nlohmann::json& manifest,
                       const nlohmann::json& results, const std::vector<std::string>& pngs,
                       const std::string& why_no_plots);

/// dir/report3d.js and report3d_data.js, the report's interactive 3D view of the calibration (raw
/// samples and the fitted ellipsoid, calibrated ones and the reference sphere); false when the
/// folder has no calibration to show.
bool write_report3d(const std::filesystem::path& dir);

/// dir/report.html of a several-unit run: the run and a line per unit with its report's link.
void write_units_page(const std::filesystem::path& dir, const nlohmann::json& manifest,
                      const nlohmann::json& results);

}  // namespace hilbench::bench
