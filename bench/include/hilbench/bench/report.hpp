#pragma once
// The run report: report.html beside PNG plots rendered offscreen by VTK (under an X server:
// Debian's VTK draws through GLX only; ./hilbench runs under xvfb-run when there is no display).
#include <optional>
#include <string>
#include <vector>

namespace hilbench::bench {

/// Renders the plots of run_dir (mag.csv, calibration.json, filtered.csv, table.csv) and writes
/// report.html. A run of several units gets a report in each units/<serial>/ and a summary page
/// with a line per unit; run_dir may also be one unit's folder. Returns the PNG files written
/// (relative to run_dir); with no X display it writes the report without plots and says why in
/// it. Throws std::runtime_error when an input file is unreadable.
std::vector<std::string> write_report(const std::string& run_dir);

/// A measurement's values over runs, in time order, with what they are judged against: an
/// individuals chart (centre line the mean, control limits mean +/- 3 sigma with sigma from the
/// moving range).
struct ControlChart {
  std::string measurement, title;
  std::vector<double> values;
  std::vector<double> hours;       // each value's run start, hours after the first
  std::vector<std::string> units;  // each value's unit (serial)
  double mean = 0, sigma = 0;      // sigma: MR-bar / 1.128
  std::optional<double> low, high;
};
/// Draws the control chart as a PNG (the plots module; needs an X display) and returns the
/// serials of the points beyond the control limits, in time order. Throws when it cannot draw.
std::vector<std::string> draw_control_chart(const std::string& png, const ControlChart& chart);

}  // namespace hilbench::bench
