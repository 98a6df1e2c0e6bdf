#pragma once
// The run folder's decoded files, written the same way by a live run and by a re-analysis from the
// raw captures, so both give the same numbers.
#include <nlohmann/json.hpp>

#include <array>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "hilbench/app/csv.hpp"
#include "hilbench/sensors/devices.hpp"

namespace hilbench::analysis {
struct Calibration;
}

namespace hilbench::bench {

/// Writes j (indented) to p; throws core::io_error naming p when any of it did not reach the file
/// (a full disk): a run folder never holds a cut file without a word said.
void write_json(const std::filesystem::path& p, const nlohmann::json& j);

struct GnssSite;
struct Profile;

/// The receiver's raw capture in a run folder, named by its model (the profile's gnss.model):
/// "raw/bn250.bin".
std::string gnss_capture_file(const Profile& profile);

/// Digits after the point in the run folder's per-sample CSVs (mag.csv, truth.csv, filtered.csv):
/// the precision of each quantity rather than of a double. Times to 1 us (samples are 6.5 ms
/// apart); measured fields to 1e-6 gauss (0.1 nT: the HMR2300R resolves 67 uG = 6.7 nT, so its
/// counts come back exactly); the table's angles to 1e-4 deg (0.36 arcsec: its registers hold
/// millidegrees).
inline constexpr int kTimeDecimals = 6, kGaussDecimals = 6, kDegDecimals = 4;
/// filtered.csv's estimates: fields to 1e-5 gauss (1 nT, a seventh of the sensor's count: the
/// filter's error is ~100 nT) and the roll from the field to 1e-3 deg (its error is ~0.1 deg).
inline constexpr int kEstimateGaussDecimals = 5, kEstimateDegDecimals = 3;

/// A per-sample CSV's path in a run folder: dir/name, or dir/name.gz in a compressed one
/// (RunOptions::compress; the readers resolve either, app::resolve_csv).
std::string derived_csv(const std::string& dir, const std::string& name, bool gzip);
/// Whether a run's manifest says its per-sample CSVs are compressed.
bool compressed_csv(const nlohmann::json& manifest);

/// The table's angles between its polls (table.csv's t_s, the angles and their rates), by the
/// cubic Hermite rule of analysis::interpolate_hermite, one time at a time: a long run's truth is
/// computed where it is needed instead of stored per sample. Reads `table` in place (it must
/// outlive this).
class TableTruth {
 public:
  /// Throws naming table.csv's line of an angle that is not a number or a time not after the last.
  explicit TableTruth(const app::Table& table);
  /// The angles (roll, pitch, yaw, deg) at t_s; false outside the polls' span (always, with fewer
  /// than two polls). `hint`: the caller's last interval, for a caller that walks forward in time.
  /// `at_rest`: whether both polls around t_s have every axis still (|rate| <= kRestRateDps).
  bool angles_at(double t_s, std::array<double, 3>& deg, size_t* hint = nullptr,
                 bool* at_rest = nullptr) const;
  /// An axis at or below this rate is holding (a real controller's rate at a hold is encoder
  /// noise).
  static constexpr double kRestRateDps = 0.1;

 private:
  double at(size_t row, size_t col) const { return v_[row * w_ + col]; }
  const double* v_;
  size_t w_, n_;
  size_t t_, ang_[3], rate_[3];
};

/// The field the calibrated samples should have: calibration.json's reference_field_gauss (the
/// run's model field) when it has one, else the fit's own magnitude.
double model_field_gauss(const nlohmann::json& calibration_json, const analysis::Calibration& cal);

/// A unit's mag.csv (sample times fitted to the device's grid, receipt times beside) and
/// truth.csv (the table's angles at each sample, from `table` as table.csv has it) in dir, a row at
/// a time. Returns the number of samples written.
size_t write_mag_files(const std::string& dir, const std::vector<sensors::MagSample>& mag,
                       double rate_hz, const app::Table& table, bool gzip);
/// One poll of the table as the bench received it: its receipt time, the controller's time and the
/// axes' positions, rates and targets.
struct TablePoll {
  double t_rx_s = 0, t_ctrl_s = 0;
  std::array<double, 3> pos_deg{}, rate_dps{}, target_deg{};
};
/// table.csv's table from the polls: controller time moved onto the host's time base by the least
/// observed link delay, strictly increasing rows only (controller time is quantised to 1 ms).
app::Table table_of_polls(const std::vector<TablePoll>& polls);
/// raw/table_polls.csv, written a row a poll while the run goes (exact: 17 digits) so that a run
/// that was killed still has its truth.
class TablePollLog {
 public:
  explicit TablePollLog(const std::string& path);
  void write(const TablePoll& p);  // flushed: a crash keeps every poll written
 private:
  std::string path_;
  std::ofstream out_;
};
std::vector<TablePoll> read_table_polls(const std::string& path);
/// table_of_polls(read_table_polls(path)) in two passes over the log, without holding the polls.
app::Table table_of_poll_log(const std::string& path);

/// gnss.csv: one row per fix.
void write_gnss_file(const std::string& dir, const std::vector<sensors::GnssFix>& fixes);

/// The site of gnss.csv: its first valid fix; throws naming the file when it has no date.
GnssSite read_gnss_site(const std::string& gnss_csv);
/// The same from fixes in memory, rounded as gnss.csv writes them (so both give the same field).
GnssSite site_of_fixes(const std::vector<sensors::GnssFix>& fixes);

/// A JSON file's document; throws naming the file and what is wrong with it (cannot open, empty,
/// not JSON at byte N).
nlohmann::json load_json_file(const std::string& path);

/// When a profile step began (steps.csv: step,line,"what",t_start_s; bench seconds).
struct StepStart {
  size_t step = 0;  // 1-based, as the progress line counts
  int line = 0;     // in the profile
  std::string what;
  double t_s = 0;
  std::string kind;  // move, hold, sine, rate (empty in a steps.csv from before it was written)
};
void write_steps(const std::string& path, const std::vector<StepStart>& steps);
/// The steps of a run's steps.csv; empty when there is none.
std::vector<StepStart> read_steps(const std::string& path);

/// `hilbench analyze`: decodes run_dir's raw captures again (chunk by chunk, at their receipt
/// times), takes its table.csv, and writes mag.csv, gnss.csv, truth.csv, calibration.json,
/// filtered.csv and results.json into out_dir (created; never an existing folder). Returns
/// results.json's document.
nlohmann::json reanalyze(const std::string& run_dir, const std::string& out_dir);

/// The file a live run holds locked (flock) in its folder.
inline constexpr const char* kRunningLockFile = ".running";
/// True when run_dir's manifest says RUNNING but no live hilbench holds the run (its process was
/// killed or crashed).
bool run_was_interrupted(const std::string& run_dir);
/// Recovers such a run in place: table.csv from raw/table_polls.csv, each unit's files from its
/// raw capture (as a re-analysis would), gnss.csv, results.json and the manifest, both with the
/// outcome INTERRUPTED, and the database row (db_path: the run's own database when empty, as its
/// manifest names it; none when that is empty too). Returns results.json's document.
nlohmann::json recover_interrupted(const std::string& run_dir, const std::string& db_path);

}  // namespace hilbench::bench
