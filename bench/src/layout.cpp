#include "hilbench/bench/layout.hpp"

#include "hilbench/bench/names.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

std::string RunLayout::capture_file(const std::string& model) {
  return "raw/" + model + ".bin";
}

fs::path RunLayout::first_capture(size_t i, const std::string& model) const {
  // Several units are told apart by their serial numbers, which come later: a numbered capture
  // until then, moved into the unit's folder once it is known.
  if (one_unit()) return run_dir_ / capture_file(model);
  return run_dir_ / "raw" / ("magnetometer-" + std::to_string(i + 1) + ".bin");
}

std::string RunLayout::unit_dir_name(const std::string& serial) const {
  return one_unit() ? "." : "units/" + folder_name(serial);
}

fs::path RunLayout::unit_dir(const std::string& serial) const {
  return one_unit() ? run_dir_ : run_dir_ / unit_dir_name(serial);
}

fs::path RunLayout::unit_capture(const std::string& serial, const std::string& model) const {
  return unit_dir(serial) / capture_file(model);
}

fs::path RunLayout::folder_of(const fs::path& run_dir, const nlohmann::json& unit_entry) {
  const std::string rel = unit_dir_of_manifest(unit_entry.value("dir", "."));
  return rel == "." ? run_dir : run_dir / rel;
}

nlohmann::json RunLayout::unit_context(const nlohmann::json& manifest,
                                       const std::string& serial) const {
  nlohmann::json ctx = manifest;
  if (!one_unit()) ctx["unit"] = serial;
  return ctx;
}

std::pair<core::Outcome, std::string> RunLayout::judge(const std::vector<UnitResult>& units,
                                                       const nlohmann::json& manifest) const {
  if (units.empty()) return {core::Outcome::kError, "no unit was identified"};
  if (one_unit()) return {units[0].verdict, units[0].reason};
  const nlohmann::json r = run_results(units, manifest);
  return {core::outcome_or_error(r.at("verdict").get<std::string>()),
          r.at("reason").get<std::string>()};
}

nlohmann::json RunLayout::run_results_file(const std::vector<UnitResult>& units,
                                           const nlohmann::json& manifest, core::Outcome outcome,
                                           const std::string& reason) const {
  nlohmann::json summary = run_results(units, manifest);
  if (one_unit() && units.size() == 1 &&
      !units[0].results.value("measurements", nlohmann::json::array()).empty()) {
    nlohmann::json r = units[0].results;
    r["units"] = std::move(summary["units"]);
    return r;
  }
  summary["verdict"] = core::name(outcome);
  summary["reason"] = reason;
  return summary;
}

}  // namespace hilbench::bench
