// hilbench: the command line. Each subcommand lives in a file of its own (cli/*.cpp).
#include <algorithm>
#include <csignal>
#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

#include "command.hpp"
#include "hilbench/app/memory.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/core/lookup.hpp"
#include "hilbench/version.hpp"

namespace {
// A mistyped option (--ouy for --out): the nearest of the command's own options, if one is near.
void suggest_option(const CLI::App& app, int argc, char** argv) {
  const CLI::App* cmd = &app;
  for (bool deeper = true; deeper;) {
    deeper = false;
    for (const CLI::App* sub : cmd->get_subcommands({}))
      if (sub->parsed()) cmd = sub, deeper = true;
  }
  std::vector<std::string> known;
  for (const CLI::Option* o : cmd->get_options())
    for (const auto& l : o->get_lnames()) known.push_back("--" + l);
  std::vector<std::string_view> names(known.begin(), known.end());
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.rfind("--", 0) != 0 || arg.size() < 3) continue;
    arg = arg.substr(0, arg.find('='));
    if (std::find(known.begin(), known.end(), arg) != known.end()) continue;
    if (const std::string near = hilbench::core::nearest_name(arg, names); !near.empty())
      std::fprintf(stderr, "hilbench: no option '%s' (did you mean '%s'?)\n", arg.c_str(),
                   near.c_str());
  }
}

void on_signal(int sig) {
  hilbench::cli::note_stop_signal(sig);
  hilbench::bench::stop_database_waits();
}
}  // namespace

int main(int argc, char** argv) {
  using namespace hilbench::cli;
  hilbench::app::keep_freed_memory();
  CLI::App app{"hilbench: hardware-in-the-loop bench for magnetometer/GNSS attitude measurement (" +
               std::string(hilbench::kCodeVersion) + ")"};
  app.name("hilbench");
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string(hilbench::kCodeVersion));
  std::vector<std::unique_ptr<Command>> commands;
  for (auto add : {add_demo, add_run, add_history, add_stats, add_sync, add_calibration,
                   add_calibrate, add_filter, add_field, add_sim, add_turntable, add_analyze,
                   add_decode, add_validate, add_station, add_doctor})
    commands.push_back(add(app));
  // Usage errors exit 2 (CLI11's own codes, 105-109, mean nothing to a script); help and
  // --version exit 0. A mistyped command gets the nearest one.
  if (argc < 2) {
    std::printf("%s", app.help().c_str());
    return 0;
  }
  // For the build (not in --help): the man page and the completion, from this parser.
  if (argc == 2 && std::string_view(argv[1]) == "--man") {
    std::printf("%s", man_page(app).c_str());
    return 0;
  }
  if (argc == 2 && std::string_view(argv[1]) == "--bash-completion") {
    std::printf("%s", bash_completion(app).c_str());
    return 0;
  }
  if (argv[1][0] != '-') {
    std::vector<std::string_view> names;
    for (const auto* sub : app.get_subcommands({})) names.push_back(sub->get_name());
    if (std::find(names.begin(), names.end(), std::string_view(argv[1])) == names.end()) {
      const std::string near = hilbench::core::nearest_name(argv[1], names);
      std::fprintf(stderr, "hilbench: no command '%s'%s; `hilbench --help` lists them\n", argv[1],
                   near.empty() ? "" : (" (did you mean '" + near + "'?)").c_str());
      return 2;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);  // prints help, the version, or the error with its usage
    if (rc != 0) suggest_option(app, argc, argv);
    return rc == 0 ? 0 : 2;
  }
  // A closed terminal or a dropped SSH session (SIGHUP) stops as SIGTERM does: the table brought
  // to rest, the run ABORTED and recorded. A reader gone from a pipe is no reason to stop.
  signal_stop();  // made before a handler can ask it
  install_crash_report();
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
