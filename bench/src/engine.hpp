#pragma once
// The run engine's inside (run.cpp): a Run is its stages in order, prepare -> connect -> configure
// sensors -> start logging -> home -> steps -> teardown -> write files -> analyse -> record. What
// a stage hands the next is a value of its own: the Plan (prepare), the Session (connect: what
// the run talks to, each unit's UnitRun), the Capture (logging), the WrittenRun (the files: all
// the analysis takes), the Manifest (filled in by each).
#include <array>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilbench/analysis/field.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/app/lock.hpp"
#include "hilbench/bench/events.hpp"
#include "hilbench/bench/layout.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/bench/station_file.hpp"
#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/sensors/devices.hpp"
#include "hilbench/turntable/client.hpp"
#include "manifest.hpp"

namespace hilbench::bench {

/// A run that must stop now: the reason becomes the ABORTED record.
struct Abort : Error {
  using Error::Error;
};

/// Devices' streams read into the run by one thread waiting on all their ports at once (one wake
/// for the samples of an instant, not one a device). Each stream runs until stopped, until its
/// device is silent for its silence_s, or until its port goes: its `fail` is told which, once, and
/// the others go on.
class StreamLogger {
 public:
  struct Stream {
    std::string name;  // "HMR2300R 2300R-00917 on /dev/pts/3"
    int fd = -1;       // readable when `read` has something
    double silence_s = 1;
    /// Reads what is there (waiting until deadline_s at most) and keeps it; true when it got
    /// something. Throws when the port has gone.
    std::function<bool(double deadline_s)> read;
    std::function<void(const std::string& why)> fail;
    /// Told once the stream is given up (its device's stop_listening): a port that nobody reads
    /// must not hold a lockstep clock.
    std::function<void()> abandon;
  };
  /// A stream of a device whose poll_until(deadline_s, out) appends Samples, handed to keep.
  template <typename Device, typename Sample>
  static Stream of(std::string name, Device& device, double silence_s,
                   std::function<void(std::vector<Sample>& got)> keep,
                   std::function<void(const std::string& why)> fail) {
    auto got = std::make_shared<std::vector<Sample>>();
    return {std::move(name),
            device.wait_fd(),
            silence_s,
            [&device, got, keep](double deadline_s) {
              device.poll_until(deadline_s, *got);
              if (got->empty()) return false;
              keep(*got);
              got->clear();
              return true;
            },
            std::move(fail),
            [&device] { device.stop_listening(); }};
  }
  StreamLogger(core::Clock& clock, std::vector<Stream> streams);
  void stop();

 private:
  void loop(std::vector<Stream> streams);
  core::Clock& clock_;
  std::atomic<bool> running_{true};
  core::Thread thread_;
};

/// A raw capture: the exact bytes in NAME.bin, each chunk's offset and receipt time in
/// NAME.idx.csv beside it.
class RawRecorder {
 public:
  explicit RawRecorder(const std::filesystem::path& bin);
  /// The capture goes on under another name (a unit's folder, once its serial number is known).
  void move_to(const std::filesystem::path& bin);
  void write(const uint8_t* d, size_t n, double t_s);
  /// The capture ends here: what the port receives later (the teardown giving the device back)
  /// is not the run's.
  void close();
  uint64_t bytes() const {
    std::lock_guard<std::mutex> g(m_);  // read while a logger writes (the interim manifest)
    return offset_;
  }

 private:
  void open(const std::filesystem::path& bin);
  mutable std::mutex m_;
  std::filesystem::path bin_;
  std::ofstream bytes_, index_;
  uint64_t offset_ = 0;
  double last_t_s_ = 0;
  bool closed_ = false;
};

/// One magnetometer on the table: where it is, what it says it is (what it sends is its
/// UnitCapture, at the same index).
struct UnitRun {
  size_t index = 0;  // its place in Session::units and Capture::units
  sensors::MagPort port;
  int line = -1;       // its shared RS-485 line (an index into Session::lines), -1: its own port
  size_t on_line = 0;  // its place on that line
  double rate_hz = 0;  // its samples' rate: the profile's, or on a line the poll's
  std::string serial;  // as the device reports it
  // Its folder, once that serial is accepted (known by, and its own on the run): a unit without
  // one is no unit of the run, and nothing of it is written, analysed or recorded.
  std::filesystem::path dir;
  std::unique_ptr<RawRecorder> raw;
  std::unique_ptr<sensors::Magnetometer> mag;
};

/// What one unit sent, as its logger collects it.
struct UnitCapture {
  std::vector<sensors::MagSample> samples;  // until mag.csv is written
  uint64_t stream_start = 0;                // where its sample stream begins in its raw capture
  sensors::StreamStats stats;               // its decoder's, at teardown
  uint64_t sent = 0;                        // --sim: what its simulator sent
  std::string failure;                      // why it stopped sending (the others go on)
};

/// Units of one model sharing an RS-485 line, polled in turn by one thread.
struct LineRun {
  std::string device;
  std::vector<UnitRun*> units;
  std::unique_ptr<sensors::MagnetometerBus> bus;
  int rate_hz = 0;  // each unit's poll rate
  core::Thread poller;
};

using TableSample = TablePoll;

// The devices a run opens: on hardware the station file's (else the command line's), in
// simulation the simulated world's.
struct BenchDevices {
  std::string turntable_uri, gnss_dev;
  std::vector<std::string> mag_devs;
  std::vector<int> mag_bauds;
  std::vector<int> mag_ids;  // a unit's ID on a shared line, -1: its own port
};

/// The first stage as a value: what a run is to do, from its options alone, checked before
/// anything exists (no folder, no device, no database row). Throws ProfileError naming every
/// problem found (`hilbench validate` reports the same).
struct Plan {
  Profile profile;
  SimConfig sim_config;                     // --sim: the simulated world
  std::optional<StationFile> station_file;  // --station-config
  std::string table_config;                 // the real table's limits file (given or the station's)
  std::filesystem::path dir;                // the run folder, not there yet
};
Plan plan_run(const RunOptions& opt);

/// What connect opens (and the simulated world it starts) and teardown closes: what the run
/// talks to, with where its files lie once the number of units is known.
struct Session {
  std::unique_ptr<analysis::ReferenceField> field;  // the WMM: the simulated world's and analysis'
  std::unique_ptr<SimWorld> world;                  // --sim
  std::vector<std::unique_ptr<core::Timer>> sim_events;
  std::unique_ptr<turntable::TurntableClient> table;
  std::unique_ptr<turntable::Heartbeat> heartbeat;
  std::string gnss_dev;
  std::optional<RunLayout> layout;
  std::vector<std::unique_ptr<UnitRun>> units;
  std::vector<std::unique_ptr<LineRun>> lines;
  std::unique_ptr<RawRecorder> gnss_raw;
  std::unique_ptr<sensors::Gnss> gnss;
};

/// What the loggers collect while the table moves (under Run::m_ while they run); write_files
/// makes the run's files of it.
struct Capture {
  std::vector<UnitCapture> units;        // one a Session::units entry, made before logging starts
  std::optional<TableSample> last_poll;  // every poll is in raw/table_polls.csv (poll_log)
  size_t n_table_polls = 0;
  std::unique_ptr<TablePollLog> poll_log;  // the truth, should the run die
  std::vector<sensors::GnssFix> fixes;
  sensors::StreamStats gnss_stats;
  std::vector<StepStart> step_starts;  // steps.csv: the report's timeline
};

/// What the files stage hands the analysis, and nothing else: the table's truth as table.csv has
/// it, the receiver's fixes, and each identified unit's folder (its mag.csv), rate and counts.
struct WrittenRun {
  struct Unit {
    std::string serial;
    std::filesystem::path dir;
    double rate_hz = 0;
    nlohmann::json counts;  // as manifest.json has them
    std::string failure;    // why it stopped sending before the run's end; "" if it did not
  };
  app::Table table;
  std::vector<sensors::GnssFix> fixes;
  std::vector<Unit> units;  // the accepted units (UnitRun::dir), in the run's order
};

class Run {
 public:
  explicit Run(const RunOptions& opt);
  ~Run();
  RunResult execute();

 private:
  BenchDevices hardware_devices() const;
  /// Detail for run.log (and the terminal with --verbose); a warning for every observer.
  void detail(const std::string& text);
  void warn(const std::string& text);
  // The stages, in order.
  void take_bench_locks();
  void prepare();
  void connect();
  void configure_sensors();
  void start_logging();
  void home();
  void execute_step(size_t i);
  void teardown();
  void release_devices();
  WrittenRun write_files(Capture capture);
  void note_captures(const Capture& capture);
  void hold_running_lock();
  void release_running_lock();
  void analyse(const WrittenRun& written);
  void record();

  void make_clock();
  void stage(const std::string& name);
  void emit(const std::function<void(RunObserver&)>& f);
  void end(core::Outcome outcome, const std::string& reason);
  void poll_table();
  void poll_line(LineRun& line);
  void fail(const std::string& why);
  std::string failed();
  void unit_failed(UnitRun& u, const std::string& why);
  void check_abort();
  double link_silence_s();
  Abort link_lost(double silent_s) const;
  void wait_event(double t_end);
  void wait_until_s(double t_end);
  void commanded();
  std::optional<turntable::TableState> fresh_state();
  void wait_in_position(const std::array<double, 3>& target, double timeout_s,
                        const std::string& what);

  const RunOptions& opt_;
  // This host's hold on the bench's devices (hardware path), taken in prepare before anything is
  // opened; declared first so it goes last, after every device is closed and given back.
  std::vector<app::DeviceLock> locks_;
  std::shared_ptr<StopHandle> stop_;  // this run's alone (RunOptions::stop, or its own)
  const std::chrono::steady_clock::time_point wall_start_;
  Plan plan_;  // what prepare found the run is to do (plan_run)
  Manifest manifest_;
  nlohmann::json results_;
  RunResult result_;
  std::vector<RunObserver*> observers_;
  std::vector<std::string> early_warnings_;  // said before there was anyone to tell
  std::string typed_id_ = "serial";          // the station file's typed_id
  // Empty while nothing has decided it: no fault so far, no verdict yet. The first one stays.
  std::optional<core::Outcome> outcome_;
  std::string reason_;

  // Declared first, destroyed last: everything below waits on the clock.
  std::unique_ptr<core::Clock> clock_;
  std::unique_ptr<core::Member> engine_;
  std::unique_ptr<core::Condition> changed_;  // the table's state changed, or a device failed
  Session session_;                           // connect's: what the run talks to
  std::unique_ptr<StreamLogger> logger_;      // every streaming device
  core::Thread poller_;
  std::atomic<bool> logging_{true};

  std::mutex m_;     // what the loggers and the engine share
  Capture capture_;  // what the loggers collect (under m_ while they run)
  std::optional<turntable::TableState> latest_;  // the table as last polled
  double last_poll_ok_s_ = 0;
  double command_t_s_ = -core::kNever;  // the last command: polls after it show what it did
  bool wake_after_command_ = false;     // wake the engine at the first such poll
  std::string failure_;                 // the first failure: ends the run ABORTED
  int running_fd_ = -1;                 // the lock on RUN/.running while the run lives

  std::array<double, 3> at_{0, 0, 0};  // where the table stands between steps
  double simulated_s_ = 0, live_wall_s_ = 0;
};

}  // namespace hilbench::bench
