#include "runlog.hpp"

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/basic_file_sink.h>

#include <cstdio>

#include "hilbench/bench/run.hpp"

namespace hilbench::bench {

RunLog::RunLog(const std::filesystem::path& file, std::function<double()> run_time_s)
    : run_time_s_(std::move(run_time_s)) {
  auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(file.string(), false);
  log_ = std::make_shared<spdlog::logger>("run", std::move(sink));  // not in spdlog's registry
  log_->set_formatter(std::make_unique<spdlog::pattern_formatter>("%Y-%m-%dT%H:%M:%S.%eZ %-7l %v",
                                                                  spdlog::pattern_time_type::utc));
  log_->set_level(spdlog::level::debug);
  log_->flush_on(spdlog::level::debug);
}

RunLog::~RunLog() = default;

void RunLog::write(spdlog::level::level_enum level, const std::string& text) {
  char t[32];
  std::snprintf(t, sizeof t, "t=%9.3f s ", run_time_s_());
  try {
    log_->log(level, "{}{}", t, text);
  } catch (...) {  // a full disk loses log lines, never the run
  }
}

void RunLog::on_stage(const std::string& stage) {
  write(spdlog::level::info, "stage: " + stage);
}
void RunLog::on_line(const std::string& text) {
  write(spdlog::level::info, text);
}
void RunLog::on_detail(const std::string& text) {
  write(spdlog::level::debug, text);
}
void RunLog::on_warning(const std::string& text) {
  write(spdlog::level::warn, text);
}
void RunLog::on_step(size_t index, size_t count, const std::string& label, double t_s,
                     double total_s) {
  char b[96];
  std::snprintf(b, sizeof b, "step %zu/%zu at t=%.3f s of %.1f s: ", index, count, t_s, total_s);
  write(spdlog::level::info, b + label);
}
void RunLog::on_samples(const std::string& unit, size_t samples, uint64_t dropped_bytes) {
  write(spdlog::level::debug, "unit " + unit + ": " + std::to_string(samples) + " samples, " +
                                  std::to_string(dropped_bytes) + " dropped bytes so far");
}
void RunLog::on_unit_failed(const std::string& unit, const std::string& why) {
  write(spdlog::level::warn, "unit " + unit + " stopped: " + why);
}
void RunLog::on_measurement(const std::string& unit, const nlohmann::json& m) {
  write(spdlog::level::debug,
        "measurement" + (unit.empty() ? "" : " of " + unit) + ": " + m.dump());
}
void RunLog::on_unit_verdict(const std::string& unit, core::Outcome verdict,
                             const std::string& reason) {
  write(spdlog::level::info,
        "unit " + unit + ": " + core::to_string(verdict) + (reason.empty() ? "" : ": " + reason));
}
void RunLog::on_finished(const RunResult& result, const nlohmann::json& /*manifest*/,
                         const nlohmann::json& /*results*/) {
  write(core::accepted(result.outcome) ? spdlog::level::info : spdlog::level::warn,
        "run " + core::to_string(result.outcome) +
            (result.reason.empty() ? "" : ": " + result.reason));
  log_->flush();
}

}  // namespace hilbench::bench
