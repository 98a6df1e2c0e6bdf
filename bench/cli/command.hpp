#pragma once
// The command line: one file per subcommand (cli/*.cpp), each with its own options. A subcommand
// registers itself on the app and runs when it was the one parsed.
#include <CLI/CLI.hpp>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "hilbench/bench/run.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/core/clock.hpp"
#include "hilbench/core/outcome.hpp"

namespace hilbench::cli {

namespace fs = std::filesystem;

/// A subcommand: its constructor adds it to the app with its options (on sub_).
class Command {
 public:
  Command(CLI::App& app, const std::string& name, const std::string& description)
      : sub_(*app.add_subcommand(name, description)) {}
  virtual ~Command() = default;
  bool parsed() const { return sub_.parsed(); }
  /// Runs the parsed subcommand; returns the process's exit code.
  virtual int run() = 0;

 protected:
  CLI::App& sub_;
};

std::unique_ptr<Command> add_run(CLI::App& app);
std::unique_ptr<Command> add_demo(CLI::App& app);
std::unique_ptr<Command> add_history(CLI::App& app);
std::unique_ptr<Command> add_stats(CLI::App& app);
std::unique_ptr<Command> add_sync(CLI::App& app);
std::unique_ptr<Command> add_calibration(CLI::App& app);
std::unique_ptr<Command> add_calibrate(CLI::App& app);
std::unique_ptr<Command> add_filter(CLI::App& app);
std::unique_ptr<Command> add_field(CLI::App& app);
std::unique_ptr<Command> add_sim(CLI::App& app);
std::unique_ptr<Command> add_turntable(CLI::App& app);
std::unique_ptr<Command> add_analyze(CLI::App& app);
std::unique_ptr<Command> add_decode(CLI::App& app);
std::unique_ptr<Command> add_validate(CLI::App& app);
std::unique_ptr<Command> add_station(CLI::App& app);
std::unique_ptr<Command> add_doctor(CLI::App& app);

/// The simulated bench of `sim bench` (and `doctor --sim`): its world started on the host's clock,
/// a station file naming its devices and the table's limits beside it (FILE.table.yaml), both
/// removed when it ends.
class SimBench {
 public:
  SimBench(const std::string& station_file, const std::string& sim_config, uint64_t seed,
           bool utc_from_config);
  ~SimBench();
  bench::SimWorld& world() { return *world_; }

 private:
  std::string station_file_, table_file_;
  core::WallClock clock_;
  std::unique_ptr<analysis::ReferenceField> field_;
  std::unique_ptr<bench::SimWorld> world_;
};

/// The man page (roff) and the bash completion script, from the parser's tree (the build writes
/// both: hilbench --man, hilbench --bash-completion).
std::string man_page(const CLI::App& app);
std::string bash_completion(const CLI::App& app);

/// A finite number within [lo, hi]: CLI::Range lets NaN through (every comparison with it is
/// false).
CLI::Validator finite_in(double lo, double hi);
/// A finite number >= 0 (0 where the help says it means "estimated" or "default").
CLI::Validator finite_non_negative();

/// The signal (SIGINT, SIGTERM) that asked this process to stop, 0 while none came.
int stop_signal();
/// For the signal handler (async-signal-safe): notes the signal and stops the run of this
/// process (signal_stop), if one is on.
void note_stop_signal(int sig) noexcept;
/// The stop handle the run commands give their run (a process runs one): the signal handler asks
/// it. Made on the first call, which main makes before it installs the handler.
std::shared_ptr<bench::StopHandle> signal_stop();

/// On a crash (SIGSEGV, SIGBUS, SIGFPE, SIGILL): the signal and the stack as addresses
/// (`addr2line -f -e hilbench +OFFSET` names them) on stderr, then the signal's own end (a core
/// where the system keeps them). Not in sanitizer builds: theirs report better.
void install_crash_report();

/// --db on a command: the results database, a file (SQLite) or a postgresql:// URI.
CLI::Option* add_db_option(CLI::App& sub, std::string& db, bool empty_means_none);
/// The database a command uses: --db when given; else, for simulated runs, the database of their
/// own (records::default_simulated_database()); else the station file's `database:` (when a
/// station file is given); else records::default_database() ($XDG_DATA_HOME/hilbench/hilbench.db).
std::string resolve_db(const CLI::Option* db_option, const std::string& db,
                       const std::string& station_file = "", bool simulated = false);

/// Throws when path exists and force is not set: no command overwrites a file unasked.
void refuse_to_overwrite(const std::string& path, bool force);

// Shared by run, demo and analyze.
/// A new run folder under root named by the UTC time (…-2, -3 when taken).
std::string fresh_run_dir(const std::string& root);
/// report.html and its plots; a failure to draw is a warning, never the run's result.
void report(const std::string& dir);
/// Prints the verdict, the folder, the report and the record; returns exit_code(outcome).
int print_result(const bench::RunResult& r);
/// Exit status of an outcome: 0 PASS or MARGINAL, 1 FAIL, 2 ERROR, ABORTED or INTERRUPTED.
int exit_code(core::Outcome outcome);

}  // namespace hilbench::cli
