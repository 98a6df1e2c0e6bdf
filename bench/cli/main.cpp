// hilbench: the command line. Each subcommand lives in a file of its own (cli/*.cpp).
#include <csignal>
#include <cstdio>

#include "command.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/core/memory.hpp"
#include "hilbench/version.hpp"

namespace {
void on_signal(int sig) {
  hilbench::cli::note_stop_signal(sig);
  hilbench::bench::stop_database_waits();
  hilbench::bench::request_abort_from_signal(hilbench::bench::stop_signal_reason(sig));
}
}  // namespace

int main(int argc, char** argv) {
  using namespace hilbench::cli;
  hilbench::core::keep_freed_memory();
  CLI::App app{"hilbench: hardware-in-the-loop bench for magnetometer/GNSS attitude measurement (" +
               std::string(hilbench::kCodeVersion) + ")"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string(hilbench::kCodeVersion));
  std::vector<std::unique_ptr<Command>> commands;
  for (auto add : {add_demo, add_run, add_history, add_stats, add_sync, add_calibration,
                   add_calibrate, add_filter, add_field, add_sim, add_turntable, add_analyze,
                   add_decode, add_validate, add_station})
    commands.push_back(add(app));
  CLI11_PARSE(app, argc, argv);
  // A closed terminal or a dropped SSH session (SIGHUP) stops as SIGTERM does: the table brought
  // to rest, the run ABORTED and recorded. A reader gone from a pipe is no reason to stop.
  for (const int sig : {SIGINT, SIGTERM, SIGHUP, SIGQUIT}) std::signal(sig, on_signal);
  std::signal(SIGPIPE, SIG_IGN);
  try {
    for (auto& cmd : commands)
      if (cmd->parsed()) return cmd->run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hilbench: %s\n", e.what());
    return 2;
  }
  return 0;
}
