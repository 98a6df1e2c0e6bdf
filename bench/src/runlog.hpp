#pragma once
// run.log: every line of a run the terminal shows, with the detail it shows only with --verbose,
// each stamped with the UTC time and the run's clock (simulated seconds in --sim), written through
// spdlog and flushed line by line (a run that is killed keeps what it said).
#include <spdlog/logger.h>

#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "hilbench/bench/events.hpp"

namespace hilbench::bench {

class RunLog final : public RunObserver {
 public:
  /// run_time_s: the run's clock, read for each line.
  RunLog(const std::filesystem::path& file, std::function<double()> run_time_s);
  ~RunLog() override;

  void on_stage(const std::string& stage) override;
  void on_line(const std::string& text) override;
  void on_detail(const std::string& text) override;
  void on_warning(const std::string& text) override;
  void on_step(size_t index, size_t count, const std::string& label, double t_s,
               double total_s) override;
  void on_samples(const std::string& unit, size_t samples, uint64_t dropped_bytes) override;
  void on_unit_failed(const std::string& unit, const std::string& why) override;
  void on_measurement(const std::string& unit, const nlohmann::json& m) override;
  void on_unit_verdict(const std::string& unit, core::Outcome verdict,
                       const std::string& reason) override;
  void on_finished(const RunResult& result, const nlohmann::json& manifest,
                   const nlohmann::json& results) override;

 private:
  void write(spdlog::level::level_enum level, const std::string& text);
  std::shared_ptr<spdlog::logger> log_;
  std::function<double()> run_time_s_;
};

}  // namespace hilbench::bench
