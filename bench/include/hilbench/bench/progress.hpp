#pragma once
// A run on the terminal: its news, its progress line (one a step, in place on a terminal) and its
// warnings on stderr. An observer like any other: the engine prints nothing itself; the command
// line adds one, the station view one for warnings alone.
#include <cstdint>
#include <map>
#include <string>
#include <utility>

#include "hilbench/bench/events.hpp"

namespace hilbench::bench {

class TerminalProgress final : public RunObserver {
 public:
  /// quiet: warnings alone; verbose: run.log's detail too.
  TerminalProgress(bool quiet, bool verbose);
  void on_line(const std::string& s) override;
  void on_detail(const std::string& s) override;
  void on_warning(const std::string& s) override;
  void on_samples(const std::string& unit, size_t n, uint64_t dropped) override;
  void on_step(size_t i, size_t count, const std::string& what, double t_s,
               double total_s) override;
  void on_unit_failed(const std::string& unit, const std::string& why) override;
  void on_stage(const std::string& stage) override;

 private:
  void end_line();
  bool quiet_, verbose_, tty_;
  bool open_ = false;  // a progress line is on the terminal without its newline
  WallPace pace_;
  std::map<std::string, std::pair<size_t, uint64_t>> samples_;
};

}  // namespace hilbench::bench
