// Faults and bad input (issue 16): the table always stops, nothing is lost, every mistake gets a
// clear answer. These drive the real command line against real simulated devices.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/bench/records.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/core/paths.hpp"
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
    c->connect(0);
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
  o.profile_path = core::fixtures_dir() + "/profiles/short.yaml";
  o.out_dir = out;
  o.sim = true;
  o.seed = 5;
  o.quiet = true;
  o.db_path = db;
  return o;
}

}  // namespace

// A full disk (issue 16, point 3): a run folder that cannot be written is the run's ERROR, nothing
// moves, and the database (on another disk) still gets the row; a disk that fills mid-run stops
// the run with the system's reason, the table stopped, the manifest no longer RUNNING.
TEST(FullDisk, TheRunEndsWithTheReasonAndTheDatabaseStillGetsItsRow) {
  const std::string db =
      ::testing::TempDir() + "/hilbench_full_" + std::to_string(::getpid()) + ".db";
  std::filesystem::remove(db);
  {
    SmallDisk disk("16k");
    if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (needs CAP_SYS_ADMIN)";
    disk.fill();
    const auto r = bench::run_profile(short_sim_run(disk.dir() + "/full_at_start", db));
    EXPECT_EQ(r.outcome, "ERROR");
    EXPECT_NE(r.reason.find("the run folder cannot be written"), std::string::npos) << r.reason;
    EXPECT_NE(r.reason.find("No space left on device"), std::string::npos) << r.reason;
    EXPECT_EQ(r.simulated_seconds, 0) << "the table moved without a place to log";
  }
  {
    SmallDisk disk("200k");  // room for the start of the captures, not for the run
    ASSERT_TRUE(disk.mounted());
    const auto r = bench::run_profile(short_sim_run(disk.dir() + "/fills_mid_run", db));
    EXPECT_TRUE(r.outcome == "ABORTED" || r.outcome == "ERROR") << r.outcome;
    EXPECT_NE(r.reason.find("No space left on device"), std::string::npos) << r.reason;
    std::ifstream man(disk.dir() + "/fills_mid_run/manifest.json");
    std::stringstream text;
    text << man.rdbuf();
    EXPECT_EQ(text.str().find("\"RUNNING\""), std::string::npos) << text.str();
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
