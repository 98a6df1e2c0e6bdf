#include <execinfo.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <limits>

#include "command.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/report.hpp"
#include "hilbench/bench/station_file.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::cli {

namespace {
std::atomic<int> g_stop_signal{0};
std::atomic<bench::StopHandle*> g_signal_stop{nullptr};  // signal_stop's, for the handler
}  // namespace

namespace {
// A finite number within [lo, hi]; `range` words the bound for the help and the refusal.
CLI::Validator finite_within(double lo, double hi, const std::string& range) {
  return CLI::Validator(
      [lo, hi, range](std::string& s) -> std::string {
        double v = 0;
        if (!CLI::detail::lexical_cast(s, v) || !std::isfinite(v) || v < lo || v > hi)
          return "'" + s + "' is not a finite number " + range;
        return "";
      },
      "FINITE " + range);
}
}  // namespace

CLI::Validator finite_in(double lo, double hi) {
  return finite_within(
      lo, hi, "within [" + CLI::detail::to_string(lo) + ", " + CLI::detail::to_string(hi) + "]");
}

CLI::Validator finite_non_negative() {
  return finite_within(0, std::numeric_limits<double>::infinity(), ">= 0");
}

int stop_signal() {
  return g_stop_signal.load();
}

void note_stop_signal(int sig) noexcept {
  g_stop_signal = sig;
  if (bench::StopHandle* h = g_signal_stop.load())
    h->request_from_signal(bench::stop_signal_reason(sig));
}

namespace {
void say(const char* text) {
  size_t n = 0;
  while (text[n]) ++n;
  [[maybe_unused]] const auto w = ::write(STDERR_FILENO, text, n);
}

void on_crash(int sig) {
  // Only async-signal-safe calls (backtrace was called once before, so it loads nothing now).
  say("hilbench: crashed (");
  say(sig == SIGSEGV ? "SIGSEGV" : sig == SIGBUS ? "SIGBUS" : sig == SIGFPE ? "SIGFPE" : "SIGILL");
  say("); stack:\n");
  void* frames[64];
  ::backtrace_symbols_fd(frames, ::backtrace(frames, 64), STDERR_FILENO);
  ::raise(sig);  // SA_RESETHAND: the default action now
}
}  // namespace

void install_crash_report() {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  return;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(undefined_behavior_sanitizer)
  return;
#endif
#endif
  void* warm[1];
  ::backtrace(warm, 1);
  // Its own stack: the main thread's stack overflow is reported too.
  static char alt[64 * 1024];
  stack_t ss{};
  ss.ss_sp = alt;
  ss.ss_size = sizeof alt;
  ::sigaltstack(&ss, nullptr);
  struct sigaction sa {};
  sa.sa_handler = on_crash;
  sa.sa_flags = SA_RESETHAND | SA_ONSTACK;
  ::sigemptyset(&sa.sa_mask);
  for (const int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL}) ::sigaction(sig, &sa, nullptr);
}

std::shared_ptr<bench::StopHandle> signal_stop() {
  // Never destroyed (no destructor runs at exit): a signal may come while the process ends.
  static const auto* const h = [] {
    auto* p = new std::shared_ptr<bench::StopHandle>(std::make_shared<bench::StopHandle>());
    g_signal_stop = p->get();
    return p;
  }();
  return *h;
}

std::string fresh_run_dir(const std::string& root) {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[64];
  std::strftime(b, sizeof b, "%Y%m%dT%H%M%SZ", &tm);
  std::string base = root + "/" + b;
  std::string dir = base;
  for (int i = 2; fs::exists(dir); ++i) dir = base + "-" + std::to_string(i);
  return dir;
}

void refuse_to_overwrite(const std::string& path, bool force) {
  if (!force && fs::exists(path))
    throw Error(path + ": exists (never overwritten; give --force to replace it)");
}

// The report never costs a run its result: a failure to draw is a warning.
void report(const std::string& dir) {
  try {
    const auto pngs = bench::write_report(dir);
    if (!pngs.empty()) {
      std::printf("report: %s/report.html (%zu plots)\n", dir.c_str(), pngs.size());
    } else {
      const char* display = std::getenv("DISPLAY");
      std::printf("report: %s/report.html (no plots: %s)\n", dir.c_str(),
                  display && *display ? "the run ended before its analysis"
                                      : "no X display; VTK renders through GLX only: run under "
                                        "xvfb-run, as ./hilbench does");
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hilbench: warning: report not written: %s\n", e.what());
  }
}

CLI::Option* add_db_option(CLI::App& sub, std::string& db, bool empty_means_none) {
  return sub.add_option(
      "--db", db,
      std::string("Results database: a file (SQLite) or postgresql://[user@]host[:port]/dbname "
                  "(postgresql:///dbname?host=/socket/dir); password from PGPASSFILE or "
                  "~/.pgpass. Default: the station file's 'database', else ") +
          records::default_database() + "; simulated runs: " +
          records::default_simulated_database() + (empty_means_none ? "; \"\": none" : ""));
}

std::string resolve_db(const CLI::Option* db_option, const std::string& db,
                       const std::string& station_file, bool simulated) {
  if (db_option && db_option->count() > 0) return db;
  if (simulated) return records::default_simulated_database();
  if (!station_file.empty()) {
    const auto st = bench::load_station_file(station_file);
    if (!st.database.empty()) return st.database;
  }
  return records::default_database();
}

int print_result(const bench::RunResult& r) {
  std::printf("verdict: %s%s%s\n", core::to_string(r.outcome).c_str(),
              r.reason.empty() ? "" : " - ", r.reason.c_str());
  std::printf("run folder: %s\n", r.run_dir.c_str());
  report(r.run_dir);
  if (r.units.size() > 1)
    for (const auto& u : r.units)
      std::printf("  unit %-16s %s%s%s\n", u.serial.c_str(), core::to_string(u.verdict).c_str(),
                  u.reason.empty() ? "" : " - ", u.reason.c_str());
  if (r.db_row > 0)
    std::printf("recorded as run %lld (hilbench history%s)\n", static_cast<long long>(r.db_row),
                r.simulated ? " --mode simulated" : "");
  if (r.wall_seconds > 0 && r.simulated)
    std::printf("simulated %.1f s in %.1f s wall (%.1fx real time)\n", r.simulated_seconds,
                r.wall_seconds, r.simulated_seconds / r.wall_seconds);
  else if (r.wall_seconds > 0)
    std::printf("took %.1f s (motion and logging %.1f s)\n", r.wall_seconds, r.live_wall_seconds);
  return exit_code(r.outcome);
}

int exit_code(core::Outcome outcome) {
  if (core::accepted(outcome)) return 0;  // PASS or MARGINAL: the headline says which
  return outcome == core::Outcome::kFail ? 1 : 2;
}

}  // namespace hilbench::cli
