#pragma once
// Where a run's files lie, for one unit and for several, decided here alone. One unit: its files
// at the top of the run folder beside the run's own (the layout since the first version, which
// every tool and record reads); several: each unit's in units/<folder name of its serial>/, the
// run's own (table, GNSS, manifest, the run's results) at the top. The live run, re-analysis and
// recovery all go through it.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "hilbench/bench/run.hpp"
#include "hilbench/core/outcome.hpp"

namespace hilbench::bench {

class RunLayout {
 public:
  RunLayout(std::filesystem::path run_dir, size_t n_units)
      : run_dir_(std::move(run_dir)), n_units_(n_units) {}
  bool one_unit() const { return n_units_ == 1; }
  /// A unit's capture of `model`, relative to the unit's folder: raw/MODEL.bin.
  static std::string capture_file(const std::string& model);

  /// Unit `i`'s (from 0) capture from the start, before its serial number is known.
  std::filesystem::path first_capture(size_t i, const std::string& model) const;
  /// The unit's folder as manifest.json names it, relative to the run's: "." or units/NAME.
  std::string unit_dir_name(const std::string& serial) const;
  std::filesystem::path unit_dir(const std::string& serial) const;
  /// Where the unit's capture is once its serial number is known.
  std::filesystem::path unit_capture(const std::string& serial, const std::string& model) const;
  /// A unit's folder in a run folder that exists, as its manifest.json entry names it ("dir",
  /// "." when absent); throws when that is not a folder inside the run.
  static std::filesystem::path folder_of(const std::filesystem::path& run_dir,
                                         const nlohmann::json& unit_entry);
  /// A unit of several has a results.json of its own; the one unit's results are the run's.
  bool unit_results_apart() const { return !one_unit(); }
  /// What a unit's analysis is told of the run: the manifest, naming the unit among several (the
  /// one unit's manifest names it already).
  nlohmann::json unit_context(const nlohmann::json& manifest, const std::string& serial) const;

  /// The run's verdict from its units' (each identified unit, in order): the one unit's own, or
  /// the worst of several with each unit's reason that is not a pass.
  std::pair<core::Outcome, std::string> judge(const std::vector<UnitResult>& units,
                                              const nlohmann::json& manifest) const;
  /// The run's results.json: the one unit's analysis with the units list beside it; otherwise
  /// (several units, or one that was not analysed) the units' summary under the run's outcome.
  nlohmann::json run_results_file(const std::vector<UnitResult>& units,
                                  const nlohmann::json& manifest, core::Outcome outcome,
                                  const std::string& reason) const;

 private:
  std::filesystem::path run_dir_;
  size_t n_units_;
};

}  // namespace hilbench::bench
