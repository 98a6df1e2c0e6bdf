#include "hilbench/bench/progress.hpp"

#include <unistd.h>

#include <cstdio>

namespace hilbench::bench {

TerminalProgress::TerminalProgress(bool quiet, bool verbose)
    : quiet_(quiet), verbose_(verbose), tty_(isatty(STDERR_FILENO)) {}

void TerminalProgress::on_line(const std::string& s) {
  if (quiet_) return;
  end_line();
  std::fprintf(stderr, "%s\n", s.c_str());
}

void TerminalProgress::on_detail(const std::string& s) {
  if (verbose_) on_line(s);
}

void TerminalProgress::on_warning(const std::string& s) {
  end_line();
  std::fprintf(stderr, "hilbench: warning: %s\n", s.c_str());
}

void TerminalProgress::on_samples(const std::string& unit, size_t n, uint64_t dropped) {
  samples_[unit] = {n, dropped};
}

void TerminalProgress::on_step(size_t i, size_t count, const std::string& what, double t_s,
                               double total_s) {
  if (quiet_) return;
  size_t n = 0;
  uint64_t dropped = 0;
  for (const auto& [unit, s] : samples_) n += s.first, dropped += s.second;
  char left[32] = "";
  if (const double left_s = pace_.left_s(t_s, total_s); left_s >= 0)
    std::snprintf(left, sizeof left, ", ~%.0f s left", left_s);
  char b[240];
  std::snprintf(
      b, sizeof b, "step %zu/%zu %-28s t=%6.1f s%s  mag %zu samples%s, %llu dropped bytes", i,
      count, what.c_str(), t_s, left, n,
      samples_.size() > 1 ? (" (" + std::to_string(samples_.size()) + " units)").c_str() : "",
      static_cast<unsigned long long>(dropped));
  std::fprintf(stderr, tty_ ? "\r%s\033[K" : "%s\n", b);
  open_ = tty_;
}

void TerminalProgress::on_unit_failed(const std::string& unit, const std::string& why) {
  on_line("unit " + unit + " stopped: " + why);
}

void TerminalProgress::on_stage(const std::string& stage) {
  if (stage == "teardown") end_line();
}

void TerminalProgress::end_line() {
  if (open_) std::fprintf(stderr, "\n");
  open_ = false;
}

}  // namespace hilbench::bench
