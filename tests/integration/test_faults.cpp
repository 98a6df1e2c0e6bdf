// Faults and bad input (issue 16): the table always stops, nothing is lost, every mistake gets a
// clear answer. These drive the real command line against real simulated devices.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sqlite3.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/app/csv.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/sensors/hmr2300r.hpp"
#include "hilbench/turntable/client.hpp"
#include "hilbench/turntable/sim.hpp"

extern char** environ;

namespace {

using namespace hilbench;

// The hilbench command line as a child process, its output in a file.
class Cli {
 public:
  explicit Cli(const std::vector<std::string>& args) {
    out_ = ::testing::TempDir() + "/hilbench_cli_" + std::to_string(::getpid()) + "_" +
           std::to_string(counter_++) + ".txt";
    std::vector<std::string> all{HILBENCH_CLI};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, out_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    if (posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&fa);
  }
  ~Cli() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  bool started() const { return pid_ > 0; }
  void signal(int sig) { ::kill(pid_, sig); }
  /// The exit code (128 + signal when a signal ended it), -1 if it has not ended within limit_s.
  int wait(double limit_s = 60) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(limit_s);
    while (std::chrono::steady_clock::now() < until) {
      int st = 0;
      if (::waitpid(pid_, &st, WNOHANG) == pid_) {
        exited_ = true;
        return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return -1;
  }
  std::string output() const {
    std::ifstream f(out_);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }

 private:
  static inline int counter_ = 0;
  std::string out_;
  pid_t pid_ = -1;
  bool exited_ = false;
};

// A simulated controller at real time, as a bench's manual work sees one.
struct ManualTable {
  core::WallClock clock{1.0};
  turntable::SimulatedTable table{turntable::default_table_limits(), clock};
  turntable::ModbusTableServer server{table};
  ManualTable() { server.start(); }
  turntable::TableState state() {
    auto c = turntable::make_turntable_client(server.uri());
    c->observe();  // reads only: the command under test owns the table
    return c->poll();
  }
};

// A small tmpfs of its own: a disk that fills. Needs CAP_SYS_ADMIN (CI runs as root).
class SmallDisk {
 public:
  explicit SmallDisk(const std::string& size) {
    dir_ = ::testing::TempDir() + "/hilbench_disk_" + std::to_string(::getpid());
    std::filesystem::create_directories(dir_);
    mounted_ = ::mount("tmpfs", dir_.c_str(), "tmpfs", 0, ("size=" + size).c_str()) == 0;
  }
  ~SmallDisk() {
    if (mounted_) ::umount(dir_.c_str());
    std::filesystem::remove_all(dir_);
  }
  bool mounted() const { return mounted_; }
  const std::string& dir() const { return dir_; }
  /// Fills what is left with one file.
  void fill() {
    std::ofstream f(dir_ + "/fill", std::ios::binary);
    const std::string block(4096, 'x');
    while (f.write(block.data(), block.size())) {
    }
  }

 private:
  std::string dir_;
  bool mounted_ = false;
};

bench::RunOptions short_sim_run(const std::string& out, const std::string& db) {
  bench::RunOptions o;
  o.profile_path = app::fixtures_dir() + "/profiles/short.yaml";
  o.out_dir = out;
  o.sim = true;
  o.seed = 5;
  o.db_path = db;
  return o;
}

}  // namespace

// A full disk (issue 16, point 3): a run folder that cannot be written is the run's ERROR, nothing
// moves, and the database (on another disk) still gets the row; a disk that fills mid-run stops
// the run with the system's reason, the table stopped, the manifest no longer RUNNING.
TEST(FullDisk, AReanalysisThatCannotWriteItsFilesSaysWhich) {
  // calibration.json and results.json were written unchecked: on a full disk the analysis went on
  // and left them cut short without a word. /dev/full answers every write "No space left".
  const std::string out =
      ::testing::TempDir() + "/hilbench_reanalysis_" + std::to_string(::getpid());
  std::filesystem::remove_all(out);
  const auto r = bench::run_profile(short_sim_run(out, ""));
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const auto profile = bench::load_profile(app::fixtures_dir() + "/profiles/short.yaml");
  const auto man = nlohmann::json::parse(std::ifstream(out + "/manifest.json"));
  for (const std::string file : {"calibration.json", "results.json"}) {
    const std::string dir = out + "_" + file;
    std::filesystem::remove_all(dir);
    std::filesystem::copy(out, dir, std::filesystem::copy_options::recursive);
    // A document is written beside itself (a hidden .NAME.tmp) and renamed over it: that is
    // where the full disk must be; and no old version whose space it could take.
    std::filesystem::remove(dir + "/" + file);
    std::filesystem::create_symlink("/dev/full", dir + "/." + file + ".tmp");
    try {
      bench::analyze_run_dir(dir, profile, man);
      ADD_FAILURE() << file << " on a full disk: no error";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("No space left on device"), std::string::npos)
          << e.what();
    }
    std::filesystem::remove_all(dir);
  }
  std::filesystem::remove_all(out);
}

// A document rewritten when the disk is full (or the process killed mid-write) keeps its last
// whole version: the manifest is what a recovery starts from. It was truncated first, then
// written, so a full disk left it empty and a kill at the wrong moment left half a JSON document.
// On a full disk a new version that fits in the old one's space still replaces it.
TEST(FullDisk, ADocumentThatCannotBeRewrittenKeepsItsLastWholeVersion) {
  SmallDisk disk("64k");
  ASSERT_TRUE(disk.mounted());
  const std::filesystem::path doc = disk.dir() + "/manifest.json";
  bench::write_json(doc, {{"outcome", "RUNNING"}, {"units", {"2300R-00917"}}});
  disk.fill();
  bench::write_json(doc, {{"outcome", "ABORTED"}, {"units", {"2300R-00917"}}});  // fits
  EXPECT_EQ(bench::load_json_file(doc.string())["outcome"], "ABORTED");
  bench::write_json(doc, {{"outcome", "RUNNING"}, {"units", {"2300R-00917"}}});
  EXPECT_EQ(bench::load_json_file(doc.string())["outcome"], "RUNNING");
  nlohmann::json bigger = {{"outcome", "PASS"}, {"padding", std::string(30000, 'x')}};
  try {
    bench::write_json(doc, bigger);
    ADD_FAILURE() << "a full disk took 100 kB";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("manifest.json: write failed (No space left on device)"),
              std::string::npos)
        << e.what();
  }
  const auto kept = bench::load_json_file(doc.string());
  EXPECT_EQ(kept["outcome"], "RUNNING");
  EXPECT_EQ(kept["units"][0], "2300R-00917");
  EXPECT_FALSE(std::filesystem::exists(disk.dir() + "/.manifest.json.tmp"));
  // With room again the new version replaces it whole.
  std::filesystem::remove(disk.dir() + "/fill");
  bench::write_json(doc, bigger);
  EXPECT_EQ(bench::load_json_file(doc.string())["outcome"], "PASS");
}

TEST(FullDisk, TheRunEndsWithTheReasonAndTheDatabaseStillGetsItsRow) {
  const std::string db =
      ::testing::TempDir() + "/hilbench_full_" + std::to_string(::getpid()) + ".db";
  std::filesystem::remove(db);
  {
    SmallDisk disk("16k");
    if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (needs CAP_SYS_ADMIN)";
    disk.fill();
    const auto r = bench::run_profile(short_sim_run(disk.dir() + "/full_at_start", db));
    EXPECT_EQ(r.outcome, hilbench::core::Outcome::kError);
    EXPECT_NE(r.reason.find("the run folder cannot be written"), std::string::npos) << r.reason;
    EXPECT_NE(r.reason.find("No space left on device"), std::string::npos) << r.reason;
    EXPECT_EQ(r.simulated_seconds, 0) << "the table moved without a place to log";
  }
  {
    SmallDisk disk("200k");  // room for the start of the captures, not for the run
    ASSERT_TRUE(disk.mounted());
    const auto r = bench::run_profile(short_sim_run(disk.dir() + "/fills_mid_run", db));
    EXPECT_TRUE(r.outcome == hilbench::core::Outcome::kAborted ||
                r.outcome == hilbench::core::Outcome::kError)
        << r.outcome;
    EXPECT_NE(r.reason.find("No space left on device"), std::string::npos) << r.reason;
    std::ifstream man(disk.dir() + "/fills_mid_run/manifest.json");
    std::stringstream text;
    text << man.rdbuf();
    EXPECT_EQ(text.str().find("\"RUNNING\""), std::string::npos) << text.str();
  }
  {
    // Four units: each unit's folder fills too. A stopped unit's results.json that cannot be
    // written was a throw on an analysis worker thread, which ended the process.
    SmallDisk disk("300k");
    ASSERT_TRUE(disk.mounted());
    auto o = short_sim_run(disk.dir() + "/four_units", "");
    o.sim_config = app::fixtures_dir() + "/sim/four_units.yaml";
    const auto r = bench::run_profile(o);
    EXPECT_TRUE(r.outcome == hilbench::core::Outcome::kAborted ||
                r.outcome == hilbench::core::Outcome::kError)
        << r.outcome;
    EXPECT_NE(r.reason.find("No space left on device"), std::string::npos) << r.reason;
  }
  const auto rows = bench::run_history(db, "");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].outcome, "ERROR");
  EXPECT_NE(rows[1].reason.find("No space left on device"), std::string::npos);
  EXPECT_NE(rows[0].reason.find("No space left on device"), std::string::npos);
  std::filesystem::remove(db);
}

// Ctrl-C (or SIGTERM) while `turntable move --wait` waits stops the axis where it is and exits
// 130 (143): the table never goes on to its target on its own.
TEST(ManualMotion, ASignalDuringWaitStopsTheAxisAndExitsWithTheSignalsCode) {
  for (int sig : {SIGINT, SIGTERM}) {
    ManualTable t;
    Cli cli({"turntable", "--connect", t.server.uri(), "move", "--axis", "roll", "--target", "90",
             "--rate", "10", "--wait"});
    ASSERT_TRUE(cli.started());
    // Signal once the move is under way (whatever the host's speed): at 10 deg/s it needs 9 s.
    bool moving = false;
    for (int i = 0; i < 3000 && !moving; ++i) {
      moving = t.state().axes[0].position_deg > 1;
      if (!moving) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ASSERT_TRUE(moving) << cli.output();
    cli.signal(sig);
    EXPECT_EQ(cli.wait(), 128 + sig) << cli.output();
    const auto s = t.state();
    EXPECT_EQ(s.axes[0].rate_dps, 0) << cli.output();
    EXPECT_FALSE(s.axes[0].flags.moving);
    EXPECT_LT(s.axes[0].position_deg, 89);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_EQ(t.state().axes[0].position_deg, s.axes[0].position_deg) << "the axis moved on";
    EXPECT_NE(cli.output().find("stopping the axes"), std::string::npos) << cli.output();
  }
}

// A move on an axis that cannot move says why in the operator's words, and nothing moves.
TEST(ManualMotion, AMoveOnAnEStoppedOrDisabledAxisSaysWhatToDoFirst) {
  ManualTable t;
  Cli disable({"turntable", "--connect", t.server.uri(), "disable", "--axis", "pitch"});
  ASSERT_EQ(disable.wait(), 0) << disable.output();
  Cli move({"turntable", "--connect", t.server.uri(), "move", "--axis", "pitch", "--target", "10"});
  EXPECT_EQ(move.wait(), 2);
  EXPECT_NE(move.output().find("pitch is disabled: enable first"), std::string::npos)
      << move.output();
  Cli estop({"turntable", "--connect", t.server.uri(), "estop"});
  ASSERT_EQ(estop.wait(), 0) << estop.output();
  Cli move2({"turntable", "--connect", t.server.uri(), "move", "--axis", "roll", "--target", "10"});
  EXPECT_EQ(move2.wait(), 2);
  EXPECT_NE(move2.output().find("roll is e-stopped: reset first"), std::string::npos)
      << move2.output();
  EXPECT_EQ(t.state().axes[0].position_deg, 0);
}

// SIGKILL at 20 moments of a simulated run (issue 16, point 4): each run is either not begun,
// finished, or recoverable; `analyze` recovers it in place as INTERRUPTED (exit 2) with its
// database row, and every complete sample frame written to the capture before the kill is in the
// recovered mag.csv. The moments come from a fixed seed; where in the run each lands depends on
// the host, which is the point.
TEST(Crash, ARunKilledAtAnyMomentIsRecoveredWithEverySampleItLogged) {
  const std::string base = ::testing::TempDir() + "/hilbench_kill_" + std::to_string(::getpid());
  std::filesystem::remove_all(base);
  std::filesystem::create_directories(base);
  const std::string db = base + "/runs.db";
  std::mt19937 rng(16);
  // The moment counts from the run's first manifest, not from the process's start: a program
  // slow to start (a sanitizer build beside a compiler) must not turn every kill into one before
  // the run began. The run is paced at 20x real time (about 2 s here): it never ends sooner.
  std::uniform_real_distribution<double> moment_s(0.0, 1.9);
  int recovered = 0;
  for (int k = 0; k < 20; ++k) {
    const std::string dir = base + "/run" + std::to_string(k);
    Cli run({"run", app::fixtures_dir() + "/profiles/short.yaml", "--sim", "--time-scale", "20",
             "--out", dir, "--db", db, "--quiet"});
    ASSERT_TRUE(run.started());
    // Every fourth kill lands wherever it falls from the start (before the run began, mostly).
    if (k % 4 != 0) {
      const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(120);
      while (!std::filesystem::exists(dir + "/manifest.json") &&
             std::chrono::steady_clock::now() < give_up)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(moment_s(rng)));
    run.signal(SIGKILL);
    run.wait();
    const std::string man_path = dir + "/manifest.json";
    if (!std::filesystem::exists(man_path) || std::filesystem::file_size(man_path) == 0)
      continue;  // killed before the run began: nothing to recover
    const auto man = bench::load_json_file(man_path);
    if (man["outcome"] != "RUNNING") continue;              // it finished first
    const std::string capture = dir + "/raw/hmr2300r.bin";  // absent before the port opened
    const uint64_t capture_bytes =
        std::filesystem::exists(capture) ? std::filesystem::file_size(capture) : 0;
    Cli analyze({"analyze", dir});
    ASSERT_EQ(analyze.wait(), 2) << "kill " << k << ": " << analyze.output();
    const auto after = bench::load_json_file(man_path);
    EXPECT_EQ(after["outcome"], "INTERRUPTED") << k;
    EXPECT_EQ(bench::load_json_file(dir + "/results.json")["verdict"], "INTERRUPTED") << k;
    if (capture_bytes) {
      EXPECT_EQ(std::filesystem::file_size(capture), capture_bytes) << k;
    }
    // A kill before the devices were connected leaves a manifest without units (nothing logged).
    const auto units = man.value("units", nlohmann::json::array());
    if (units.size() == 1 && units[0].contains("raw")) {
      const uint64_t start = units[0]["raw"].value("stream_start_offset", uint64_t{0});
      const uint64_t frames = (capture_bytes - start) / sensors::hmr2300r::kBinaryFrameBytes;
      std::ifstream mag(dir + "/mag.csv");
      uint64_t samples = 0;
      for (std::string line; std::getline(mag, line);) ++samples;
      --samples;  // the header
      // Every whole frame after the stream start, but the first: the decoder locks on its CR.
      EXPECT_GE(samples + 1, frames) << "kill " << k << ": samples lost in recovery";
    }
    ++recovered;
  }
  EXPECT_GE(recovered, 10) << "too few kills landed mid-run to show anything";
  int interrupted_rows = 0;
  for (const auto& r : bench::run_history(db, "", 100))
    interrupted_rows += r.outcome == "INTERRUPTED";
  EXPECT_EQ(interrupted_rows, recovered);
  std::filesystem::remove_all(base);
}

// A damaged run (issue 16, point 5): an index cut short no longer gives a false verdict; analyze
// says which file does not fit which, and leaves no partial reanalysis/ behind to block the next
// try.
TEST(DamagedRun, ACutIndexIsFoundAndAFailedAnalyzeLeavesNothing) {
  const std::string dir = ::testing::TempDir() + "/hilbench_damaged_" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  auto o = short_sim_run(dir, "");
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const std::string idx = dir + "/raw/hmr2300r.idx.csv";
  std::ifstream in(idx);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  in.close();
  {
    std::ofstream cut(idx, std::ios::trunc);
    for (size_t i = 0; i < lines.size() / 2; ++i) cut << lines[i] << '\n';
  }
  Cli analyze({"analyze", dir});
  EXPECT_EQ(analyze.wait(), 2);
  EXPECT_NE(analyze.output().find("hmr2300r.idx.csv does not fit"), std::string::npos)
      << analyze.output();
  EXPECT_NE(analyze.output().find("the index was cut short"), std::string::npos)
      << analyze.output();
  EXPECT_FALSE(std::filesystem::exists(dir + "/reanalysis"));
  {
    std::ofstream whole(idx, std::ios::trunc);
    for (const auto& l : lines) whole << l << '\n';
  }
  Cli again({"analyze", dir});
  EXPECT_EQ(again.wait(), 0) << again.output();
  std::filesystem::remove_all(dir);
}

// Parameters (issue 16, point 6): each mistake is refused with what was wrong, before anything
// runs; none is silently replaced by a default.
TEST(Parameters, BadCommandLineValuesAreRefusedWithTheirReason) {
  const std::string csv =
      ::testing::TempDir() + "/hilbench_params_" + std::to_string(::getpid()) + ".csv";
  {
    std::ofstream f(csv);
    f << "t_s,x\n";
    for (int i = 0; i < 200; ++i) f << i * 0.01 << ',' << std::sin(i * 0.05) << '\n';
  }
  const std::string out = csv + ".out.csv";
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"filter", "--input", csv, "--column", "x", "--output", out, "--sigma", "nan"}, "--sigma"},
      {{"filter", "--input", csv, "--column", "x", "--output", out, "--alpha", "nan"}, "--alpha"},
      {{"filter", "--input", csv, "--column", "x", "--output", out, "--amax", "inf"}, "--amax"},
      {{"filter", "--input", csv, "--column", "x", "--output", out, "--sigma", "-1"}, "--sigma"},
      {{"filter", "--input", csv, "--column", "x", "--output", out, "--amax", "-5"}, "--amax"},
      {{"field", "--lat", "nan", "--lon", "0", "--date", "2026-06-01"}, "--lat"},
      {{"field", "--lat", "0", "--lon", "0", "--date", "26-06-01"}, "expected YYYY-MM-DD"},
      {{"field", "--lat", "0", "--lon", "0", "--date", "2031-06-01"}, "outside wmm2025's validity"},
      {{"calibrate", "--input", csv, "--method", "truth", "--output", out, "--lat", "91"}, "--lat"},
      {{"run", app::fixtures_dir() + "/profiles/short.yaml", "--sim", "--out", out + ".run",
        "--seed", "-1"},
       "--seed"},
      {{"decode", "--sensor", "hmr2300r", "--input", csv, "--output", out, "--skip", "-5"},
       "--skip"},
      {{"sim", "turntable", "--listen", "modbus-tcp://127.0.0.1:80000"}, "outside 0-65535"},
      {{"histroy"}, "no command 'histroy' (did you mean 'history'?)"},
      {{"run", app::fixtures_dir() + "/profiles/short.yaml", "--sim", "--ouy", out + ".run"},
       "no option '--ouy' (did you mean '--out'?)"},
      {{"sim", "bench", "--wrte-station", out}, "(did you mean '--write-station'?)"},
      {{"history", "--outcome", "PASSED"}, "--outcome 'PASSED': not an outcome"},
      {{"history", "--since", "2026-02-31"}, "no day 31 in that month"},
      {{"run"}, "profile is required"},
  };
  for (const auto& [args, says] : cases) {
    Cli cli(args);
    const int rc = cli.wait(30);
    std::string line;
    for (const auto& a : args) line += a + " ";
    EXPECT_EQ(rc, 2) << line << "\n" << cli.output();  // a usage error: 2, never CLI11's 105-109
    EXPECT_NE(rc, -1) << line << ": still running";
    EXPECT_NE(cli.output().find(says), std::string::npos) << line << "\n" << cli.output();
  }
  EXPECT_FALSE(std::filesystem::exists(out + ".run")) << "a refused run made a folder";
  std::filesystem::remove(csv);
  std::filesystem::remove(out);
}

// The sim config refuses what no real device or table could be, with its line; a CSV saved as
// "CSV UTF-8" by a spreadsheet (a byte-order mark first) reads like any other.
TEST(Parameters, ImpossibleSimConfigsAreRefusedWithTheirLineAndABomIsRead) {
  auto sim_error = [](const std::string& yaml) {
    const std::string p =
        ::testing::TempDir() + "/hilbench_simcfg_" + std::to_string(::getpid()) + ".yaml";
    std::ofstream(p) << yaml;
    try {
      bench::load_sim_config(p);
    } catch (const bench::ProfileError& e) {
      return std::string(e.what()).substr(p.size());
    }
    return std::string("no error");
  };
  EXPECT_EQ(sim_error("magnetometer:\n  noise_gauss: .nan\n"),
            ":2: noise_gauss: expected a finite number, got '.nan'");
  EXPECT_EQ(sim_error("magnetometer:\n  rate_hz: 7\n"),
            ":2: magnetometer: rate_hz 7 is not one the device offers (10, 20, 25, 30, 40, 50, 60, "
            "100, 123, 154)");
  // Beyond int's range (fuzz findings: the cast was undefined behaviour).
  EXPECT_EQ(sim_error("magnetometer:\n  rate_hz: 1.93e117\n"),
            ":2: magnetometer: rate_hz 1.93e117 is not a rate");
  EXPECT_EQ(sim_error("magnetometer:\n  baud: 6.1e9\n"), ":2: baud: 9600 or 19200");
  EXPECT_EQ(sim_error("turntable:\n  yaw: {max_rate_dps: -5}\n"),
            ":2: yaw: max_rate_dps and max_accel_dps2 must be > 0");
  EXPECT_EQ(sim_error("turntable:\n  pitch: {min_deg: 30, max_deg: -30}\n"),
            ":2: pitch: min_deg must be below max_deg");
  EXPECT_NE(sim_error("site:\n  date: 2040-01-01\n").find(":2: site date '2040-01-01': outside "),
            std::string::npos);
  const std::string csv =
      ::testing::TempDir() + "/hilbench_bom_" + std::to_string(::getpid()) + ".csv";
  std::ofstream(csv) << "\xEF\xBB\xBFt_s,x\n0,1\n1,2\n";
  const auto t = app::read_csv(csv);
  EXPECT_EQ(t.columns.at(0), "t_s");
  EXPECT_EQ(t.values("x").at(1), 2);
  std::filesystem::remove(csv);
}

// A database another process holds locked (issue 16, point 8) is waited for, not given up on
// after 5 s: the record lands once the lock is released.
TEST(Database, ARecordWaitsForALockHeldLongerThanFiveSeconds) {
  const std::string db =
      ::testing::TempDir() + "/hilbench_locked_" + std::to_string(::getpid()) + ".db";
  std::filesystem::remove(db);
  const nlohmann::json man = {{"unit", "SN-LOCK"},
                              {"profile", {{"name", "p"}, {"sha256", "0"}}},
                              {"outcome", "PASS"},
                              {"host", {{"start_utc", "2026-12-15T00:00:00Z"}}}};
  const nlohmann::json res = {{"verdict", "PASS"}, {"measurements", nlohmann::json::array()}};
  bench::record_run(db, "/runs/first", man, res);  // the database and its schema exist
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN EXCLUSIVE", nullptr, nullptr, nullptr), SQLITE_OK);
  // Taken before the lock's 6.5 s begin: the wait measured is at least theirs, however late this
  // thread runs on.
  const auto t0 = std::chrono::steady_clock::now();
  std::thread release([other] {
    std::this_thread::sleep_for(std::chrono::milliseconds(6500));
    sqlite3_exec(other, "COMMIT", nullptr, nullptr, nullptr);
  });
  EXPECT_NO_THROW(bench::record_run(db, "/runs/second", man, res));
  const double waited_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  release.join();
  sqlite3_close(other);
  EXPECT_GT(waited_s, 6);
  EXPECT_EQ(bench::run_history(db, "SN-LOCK").size(), 2u);
  std::filesystem::remove(db);
}

// Point 9: SIGTERM says SIGTERM (not Ctrl-C) and still ends in a clean ABORTED; a corrupt
// --verify-with is refused before the run, not found after it.
TEST(Signals, SigtermIsNamedAndACorruptVerifyFileIsRefusedFirst) {
  const std::string base = ::testing::TempDir() + "/hilbench_sigterm_" + std::to_string(::getpid());
  std::filesystem::remove_all(base);
  Cli run({"run", app::fixtures_dir() + "/profiles/short.yaml", "--sim", "--time-scale", "5",
           "--out", base, "--db", "", "--quiet"});
  bool running = false;
  for (int i = 0; i < 2000 && !running; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    running = std::filesystem::exists(base + "/raw/table_polls.csv");
  }
  ASSERT_TRUE(running) << run.output();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  run.signal(SIGTERM);
  EXPECT_EQ(run.wait(), 2) << run.output();
  const auto man = bench::load_json_file(base + "/manifest.json");
  EXPECT_EQ(man["outcome"], "ABORTED");
  EXPECT_EQ(man["reason"], "terminated (SIGTERM)");
  std::filesystem::remove_all(base);

  const std::string bad = base + ".calibration.json";
  std::ofstream(bad) << "{\"offset\": [0, 0";
  auto o = short_sim_run(base, "");
  o.verify_with = bad;
  try {
    bench::run_profile(o);
    ADD_FAILURE() << "a corrupt --verify-with was taken";
  } catch (const bench::ProfileError& e) {  // a usage mistake: refused before any folder exists
    EXPECT_NE(std::string(e.what()).find("--verify-with: " + bad + ": not valid JSON"),
              std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(base));
  std::filesystem::remove(bad);
  std::filesystem::remove_all(base);
}

// `hilbench validate` (issue 15, point 6): the checks of a run that need no connection, offline:
// exit 0 when the profile fits, 1 with file:line: reason lines, nothing written.
TEST(Validate, SaysWhatDoesNotFitWithItsLineAndWritesNothing) {
  namespace fs = std::filesystem;
  const std::string dir = ::testing::TempDir() + "/hilbench_validate_" + std::to_string(::getpid());
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string fast = dir + "/fast.yaml", broken = dir + "/broken.yaml";
  std::ofstream(fast) << "name: fast\nsteps:\n  - move: {pitch_deg: 30, rate_dps: 250}\n"
                         "  - hold: {duration_s: 1}\n  - move: {pitch_deg: 85}\n";
  std::ofstream(broken) << "name: broken\nsteps:\n  - hold: {duration_s: .inf}\n";
  const std::string table = app::fixtures_dir() + "/tables/example.yaml";
  auto listing = [&] {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename());
    std::sort(names.begin(), names.end());
    return names;
  };
  const auto before = listing();

  Cli beyond({"validate", fast, "--table-config", table});
  EXPECT_EQ(beyond.wait(), 1);
  const std::string out = beyond.output();
  EXPECT_NE(out.find(fast + ":3: step 1: pitch: rate 250.000 deg/s is outside (0, 200.000] deg/s"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find(fast + ":5: step 3: pitch: target 85.000 deg is outside the window"),
            std::string::npos)
      << out;

  Cli bad({"validate", broken, "--sim-config", app::fixtures_dir() + "/sim/default.yaml"});
  EXPECT_EQ(bad.wait(), 1);
  EXPECT_NE(bad.output().find(broken + ":3: "), std::string::npos) << bad.output();

  Cli fits(
      {"validate", app::fixtures_dir() + "/profiles/acceptance.yaml", "--table-config", table});
  EXPECT_EQ(fits.wait(), 0) << fits.output();
  EXPECT_NE(fits.output().find("fits (53 steps"), std::string::npos) << fits.output();
  EXPECT_EQ(listing(), before) << "validate wrote a file";
}

// `--axis` (issue 15, point 7): move, rate and sine need one axis, said before connecting (port 1
// has no controller: a connection attempt would say "cannot connect"); the others default to all.
TEST(ManualMotion, MoveWithoutAnAxisSaysSoBeforeConnecting) {
  Cli move({"turntable", "--connect", "modbus-tcp://127.0.0.1:1?unit=1", "move", "--target", "10"});
  EXPECT_EQ(move.wait(), 2);
  EXPECT_NE(move.output().find("move needs --axis roll|pitch|yaw"), std::string::npos)
      << move.output();
  ManualTable t;
  Cli status({"turntable", "--connect", t.server.uri(), "status"});
  EXPECT_EQ(status.wait(), 0) << status.output();
  for (const char* axis : {"roll", "pitch", "yaw"})
    EXPECT_NE(status.output().find(axis), std::string::npos) << status.output();
}

// The tools read their own outputs (issue 15, point 4): calibrate and filter take a run folder
// (x_gauss.., t_s, truth.csv joined on t_s), truth.csv has no empty rows, decode writes t_s as
// mag.csv has it, and no writer overwrites a file unless --force.
TEST(Tools, CalibrateFilterAndDecodeReadARunsOwnFiles) {
  namespace fs = std::filesystem;
  const std::string base = ::testing::TempDir() + "/hilbench_tools_" + std::to_string(::getpid());
  fs::remove_all(base);
  fs::create_directories(base);
  const auto r = bench::run_profile(short_sim_run(base + "/run", ""));
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const std::string dir = r.run_dir;
  const auto truth = app::read_csv(dir + "/truth.csv");
  for (const auto& row : truth.rows)
    for (double v : row) ASSERT_TRUE(std::isfinite(v)) << "truth.csv has an empty cell";

  const std::string cal = base + "/truth.json";
  Cli fit({"calibrate", "--run", dir, "--method", "truth", "--output", cal});
  ASSERT_EQ(fit.wait(), 0) << fit.output();
  const auto j = bench::load_json_file(cal);
  // fixtures/sim/default.yaml's hard iron, from the run's own files and reference field.
  EXPECT_NEAR(j["offset"][0].get<double>(), 0.12, 0.005);
  EXPECT_NEAR(j["offset"][1].get<double>(), -0.08, 0.005);
  Cli again({"calibrate", "--run", dir, "--method", "ellipsoid", "--output", cal});
  EXPECT_NE(again.wait(), 0);
  EXPECT_NE(again.output().find(cal + ": exists (never overwritten; give --force"),
            std::string::npos)
      << again.output();
  Cli forced({"calibrate", "--run", dir, "--method", "ellipsoid", "--output", cal, "--force"});
  EXPECT_EQ(forced.wait(), 0) << forced.output();
  EXPECT_EQ(bench::load_json_file(cal)["method"], "ellipsoid");

  const std::string filtered = base + "/x.csv";
  Cli filter({"filter", "--run", dir, "--column", "x_gauss", "--output", filtered});
  ASSERT_EQ(filter.wait(), 0) << filter.output();
  EXPECT_TRUE(app::read_csv(filtered).has("filtered"));

  const std::string decoded = base + "/decoded.csv";
  Cli decode({"decode", "--sensor", "hmr2300r", "--input", dir + "/raw/hmr2300r.bin", "--output",
              decoded});
  ASSERT_EQ(decode.wait(), 0) << decode.output();
  const auto d = app::read_csv(decoded), mag = app::read_csv(dir + "/mag.csv");
  ASSERT_EQ(d.columns.front(), "t_s");
  ASSERT_EQ(d.rows.size(), mag.rows.size());
  EXPECT_EQ(d.values("t_s"), mag.values("t_s")) << "decode's t_s is not the run's";

  // A hand-made file with an empty field: refused with its line, not a misleading fit error.
  const std::string holes = base + "/holes.csv";
  std::ofstream(holes) << "mx,my,mz,roll_deg,pitch_deg,yaw_deg\n0.1,0.2,0.3,0,0,0\n\n"
                          "0.1,0.2,0.3,,,\n";
  Cli bad({"calibrate", "--input", holes, "--method", "truth", "--field-ned", "0.3,0,0.4",
           "--output", base + "/holes.json"});
  EXPECT_NE(bad.wait(), 0);
  EXPECT_NE(bad.output().find(holes + ":4: roll_deg, pitch_deg or yaw_deg is empty"),
            std::string::npos)
      << bad.output();
  fs::remove_all(base);
}

// MARGINAL (issue 15, point 1): its own headline, accepted (exit 0), by run and by analyze.
TEST(Verdicts, AMarginalRunSaysSoAndExitsZero) {
  namespace fs = std::filesystem;
  const std::string base =
      ::testing::TempDir() + "/hilbench_marginal_" + std::to_string(::getpid());
  fs::remove_all(base);
  fs::create_directories(base);
  std::ifstream in(app::fixtures_dir() + "/profiles/short.yaml");
  std::stringstream text;
  text << in.rdbuf() << "  - {name: gnss_fixes, unit: fixes, low: 3, marginal: 100000}\n";
  const std::string profile = base + "/marginal.yaml";
  std::ofstream(profile) << text.str();
  Cli run({"run", profile, "--sim", "--quiet", "--out", base + "/run", "--db", ""});
  EXPECT_EQ(run.wait(), 0) << run.output();
  EXPECT_NE(run.output().find("verdict: MARGINAL - within limits, marginal: gnss_fixes = "),
            std::string::npos)
      << run.output();
  Cli analyze({"analyze", base + "/run"});
  EXPECT_EQ(analyze.wait(), 0) << analyze.output();
  EXPECT_NE(analyze.output().find("verdict: MARGINAL"), std::string::npos) << analyze.output();
  fs::remove_all(base);
}
