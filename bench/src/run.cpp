// The run engine: a run is a sequence of named stages (engine.hpp's Run) whose data passes between
// them as values; the files it writes are the replay artefacts. Observers hear of its progress.
#include "hilbench/bench/run.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "engine.hpp"
#include "hilbench/analysis/calibration.hpp"
#include "hilbench/app/memory.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/names.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/station_file.hpp"
#include "hilbench/bench/validate.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/core/lookup.hpp"
#include "hilbench/turntable/uri.hpp"
#include "hilbench/version.hpp"
#include "runlog.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;
using core::kNever;
using core::Outcome;
using turntable::AxisCommand;
using turntable::Command;

namespace {

/// fn(0..n-1) on up to one thread a core. A throw from fn(i) ends nothing else: once every worker
/// is done, the first one is thrown here (on a worker thread it would end the process).
void for_each_unit_in_parallel(size_t n, const std::function<void(size_t)>& fn) {
  const size_t workers = std::min<size_t>(n, std::max(1u, std::thread::hardware_concurrency()));
  std::atomic<size_t> next{0};
  std::mutex m;
  std::exception_ptr first;
  auto work = [&] {
    for (size_t i; (i = next++) < n;) try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> g(m);
        if (!first) first = std::current_exception();
      }
  };
  std::vector<std::thread> pool;
  for (size_t w = 1; w < workers; ++w) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (first) std::rethrow_exception(first);
}

// The table's truth is polled on this grid (25 Hz): cubic interpolation with the polled rates is
// then within 0.002 deg of a 0.5 Hz, 60 deg sine (analysis::interpolate_hermite).
constexpr double kTablePollPeriod_s = 0.04;
constexpr double kWatchdog_s = 1.0;  // the controller stops the table after this long unfed
// A magnetometer silent this long has stopped; a receiver, at 1 to 10 Hz, after this long.
constexpr double kMagSilence_s = 1.0, kGnssSilence_s = 3.0;

std::string host_name() {
  char b[256] = "";
  if (::gethostname(b, sizeof b - 1) != 0) return "";
  return b;
}

// The production record: junit.xml and one database row per unit, whatever the outcome. A record
// that cannot be written is reported, never a reason to lose the run folder.
class Records final : public RunObserver {
 public:
  using Say = std::function<void(const std::string&)>;
  Records(std::string db_path, RunResult& result, Say line, Say detail, Say warn)
      : db_(std::move(db_path)),
        result_(result),
        line_(std::move(line)),
        detail_(std::move(detail)),
        warn_(std::move(warn)) {}
  void on_finished(const RunResult& r, const nlohmann::json& man,
                   const nlohmann::json& res) override {
    // Each unit by the serial number it reports (a one-unit run's manifest names it so too); a
    // run that identified none by what was typed (--unit).
    std::vector<JunitSuite> suites;
    for (const auto& u : r.units) suites.push_back({u.serial, u.results});
    if (suites.empty()) suites.push_back({man.value("unit", "unknown"), res});
    // The database first and on its own: a run folder that cannot be written still gets its row,
    // and a database that cannot be reached gets it later, from the outbox.
    if (!db_.empty()) try {
        if (!records::is_postgres_uri(db_)) fs::create_directories(fs::absolute(db_).parent_path());
        std::vector<RecordedUnit> units;
        for (size_t i = 0; i < suites.size(); ++i) {
          const bool several = r.units.size() > 1;  // each unit's row has its own outcome
          units.push_back({suites[i].unit, r.units.empty() ? r.run_dir : r.units[i].dir,
                           several ? core::to_string(r.units[i].verdict) : "",
                           several ? r.units[i].reason : "", suites[i].results});
        }
        const auto rec =
            records::record_or_spool(db_, run_record(man, units), records::outbox_dir());
        if (!rec.spooled.empty())
          warn_("the record is not in the results database (" + rec.why + "): kept in " +
                rec.spooled + " until `hilbench sync` sends it");
        else
          detail_("record: " + std::to_string(rec.row_ids.size()) + " row(s) in " +
                  records::target_name(db_));
        for (size_t i = 0; i < rec.row_ids.size(); ++i) {
          if (i == 0) result_.db_row = rec.row_ids[i];
          if (i < result_.units.size()) result_.units[i].db_row = rec.row_ids[i];
        }
        if (rec.drained.stored + rec.drained.already > 0)
          line_(std::to_string(rec.drained.stored + rec.drained.already) +
                " earlier record(s) sent from the outbox");
      } catch (const std::exception& e) {
        // Neither the database nor the outbox took it: the folder still holds everything.
        warn_(std::string("database record not written (") + e.what() +
              "), nor kept in the outbox; `hilbench sync --run " + r.run_dir +
              "` sends it from the run folder later");
      }
    try {
      write_junit((fs::path(r.run_dir) / "junit.xml").string(), man, suites);
    } catch (const std::exception& e) {
      warn_(e.what());
    }
  }

 private:
  std::string db_;
  RunResult& result_;
  Say line_, detail_, warn_;
};

}  // namespace

// ---------------------------------------------------------------- StreamLogger

StreamLogger::StreamLogger(core::Clock& clock, std::vector<Stream> streams) : clock_(clock) {
  thread_ = core::Thread(clock, "stream logger", [this, streams = std::move(streams)]() mutable {
    loop(std::move(streams));
  });
}

void StreamLogger::loop(std::vector<Stream> streams) {
  std::vector<double> last_s(streams.size(), clock_.now_s());
  std::vector<char> live(streams.size(), 1);
  std::vector<pollfd> fds;
  std::vector<size_t> of_fd;
  auto give_up = [&](size_t i, const std::string& why) {
    live[i] = 0;
    if (streams[i].abandon) streams[i].abandon();
    streams[i].fail(why);
  };
  auto read = [&](size_t i, double deadline_s) {
    try {
      if (streams[i].read(deadline_s)) last_s[i] = clock_.now_s();
    } catch (const std::exception& e) {
      give_up(i, streams[i].name + " lost: " + e.what());
    }
  };
  while (running_) {
    fds.clear();
    of_fd.clear();
    double silent_at = core::kNever;
    for (size_t i = 0; i < streams.size(); ++i) {
      if (!live[i]) continue;
      fds.push_back({streams[i].fd, POLLIN, 0});
      of_fd.push_back(i);
      silent_at = std::min(silent_at, last_s[i] + streams[i].silence_s);
    }
    if (fds.empty()) return;
    const int r = clock_.wait_fds(fds.data(), fds.size(), silent_at);
    if (r < 0 && errno != EINTR) {
      for (size_t i : of_fd) give_up(i, streams[i].name + " lost: poll failed");
      return;
    }
    const double now_s = clock_.now_s();
    for (size_t k = 0; k < fds.size(); ++k) {
      const size_t i = of_fd[k];
      if (fds[k].revents) {
        read(i, now_s);  // ready: one read that does not wait
      } else if (running_ && now_s >= last_s[i] + streams[i].silence_s) {
        read(i, now_s);  // a last look (and whether the port is still there)
        if (live[i] && now_s >= last_s[i] + streams[i].silence_s) {
          char b[48];
          std::snprintf(b, sizeof b, " silent for %g s", streams[i].silence_s);
          give_up(i, streams[i].name + b);
        }
      }
    }
  }
}

void StreamLogger::stop() {
  running_ = false;
  thread_.join();
}

// ---------------------------------------------------------------- RawRecorder

RawRecorder::RawRecorder(const fs::path& bin) {
  open(bin);
}

void RawRecorder::open(const fs::path& bin) {
  fs::create_directories(bin.parent_path());
  bin_ = bin;
  bytes_.open(bin, std::ios::binary);
  fs::path idx = bin;
  idx.replace_extension(".idx.csv");
  index_.open(idx);
  index_ << "offset,t_s\n";
  if (!bytes_ || !index_) throw core::io_error(bin.string(), "cannot write");
}

void RawRecorder::move_to(const fs::path& bin) {
  std::lock_guard<std::mutex> g(m_);
  fs::create_directories(bin.parent_path());
  fs::path from_idx = bin_, to_idx = bin;
  from_idx.replace_extension(".idx.csv");
  to_idx.replace_extension(".idx.csv");
  // Open files keep their bytes across a rename: the capture goes on where it was.
  fs::rename(bin_, bin);
  fs::rename(from_idx, to_idx);
  bin_ = bin;
}

void RawRecorder::close() {
  std::lock_guard<std::mutex> g(m_);
  closed_ = true;
  bytes_.close();
  index_.close();
}

void RawRecorder::write(const uint8_t* d, size_t n, double t_s) {
  std::lock_guard<std::mutex> g(m_);
  if (closed_) return;
  // One row per instant: what one write on the far end became in reads depends on how the host
  // delivered it, not on the device (several reads at one lockstep instant are one chunk).
  if (!(offset_ > 0 && t_s == last_t_s_))
    index_ << offset_ << ',' << std::setprecision(17) << t_s << '\n';  // exact: replay must match
  last_t_s_ = t_s;
  bytes_.write(reinterpret_cast<const char*>(d), static_cast<std::streamsize>(n));
  bytes_.flush();  // a crash keeps every byte received so far
  index_.flush();
  // A capture that cannot be kept stops the stream it records (its logger says why).
  if (!bytes_ || !index_) throw core::io_error(bin_.string(), "write failed");
  offset_ += n;
}

// ---------------------------------------------------------------- Run

Run::Run(const RunOptions& opt)
    : opt_(opt),
      stop_(opt.stop ? opt.stop : std::make_shared<StopHandle>()),
      wall_start_(std::chrono::steady_clock::now()) {}

Run::~Run() {
  release_running_lock();
}

void Run::emit(const std::function<void(RunObserver&)>& f) {
  for (RunObserver* o : observers_) f(*o);
}

void Run::stage(const std::string& name) {
  emit([&](RunObserver& o) { o.on_stage(name); });
}

void Run::detail(const std::string& text) {
  emit([&](RunObserver& o) { o.on_detail(text); });
}

void Run::warn(const std::string& text) {
  if (observers_.empty()) {  // before the observers (prepare): told once they are there
    early_warnings_.push_back(text);
    return;
  }
  emit([&](RunObserver& o) { o.on_warning(text); });
}

RunResult Run::execute() {
  prepare();
  Records records(
      opt_.db_path, result_, [this](const std::string& s) { emit([&](auto& o) { o.on_line(s); }); },
      [this](const std::string& s) { detail(s); }, [this](const std::string& s) { warn(s); });
  observers_ = opt_.observers;
  observers_.push_back(&records);
  for (const auto& w : early_warnings_) warn(w);
  // The run's own log, once its folder is there (a folder that could not be made has none).
  std::unique_ptr<RunLog> log;
  if (fs::is_directory(plan_.dir)) try {
      log = std::make_unique<RunLog>(plan_.dir / "run.log", [this] { return clock_->now_s(); });
      observers_.push_back(log.get());
      detail(std::string("hilbench ") + kCodeVersion + ": " +
             (manifest_.simulated ? "simulated" : "hardware") + " run of " + opt_.profile_path +
             " (sha256 " + plan_.profile.sha256 + "), seed " + std::to_string(opt_.seed) +
             ", unit " + opt_.unit + ", station " + opt_.station + ", operator " +
             opt_.operator_name + ", folder " + result_.run_dir);
    } catch (const std::exception& e) {
      warn(std::string("no run.log: ") + e.what());
    }
  try {
    if (outcome_) throw Abort(reason_);  // no run folder: nothing may move
    check_abort();  // a stop asked before the run began: nothing is even connected
    connect();
    configure_sensors();
    start_logging();
    home();
    stage("steps");
    for (size_t i = 0; i < plan_.profile.steps.size(); ++i) execute_step(i);
  } catch (const Abort& e) {
    end(Outcome::kAborted, e.what());
  } catch (const ProfileError& e) {
    end(Outcome::kError, e.what());
  } catch (const std::exception& e) {
    // A device that could not be set up, or a link lost mid-command.
    const std::string f = failed();
    end(f.empty() ? Outcome::kError : Outcome::kAborted, f.empty() ? e.what() : f);
  }
  teardown();
  analyse(write_files(std::move(capture_)));  // the loggers are done with it
  record();
  return result_;
}

void Run::end(Outcome outcome, const std::string& reason) {
  if (outcome_) return;  // the first reason is the one
  outcome_ = outcome;
  reason_ = reason;
}

// ---- prepare: the plan, the folder, the manifest (before anything is connected)

Plan plan_run(const RunOptions& opt) {
  // Every check that needs no connection, before a folder or a database row exists: a usage
  // mistake leaves nothing behind (validate.hpp; `hilbench validate` makes the same ones).
  OfflineInputs in;
  in.profile_path = opt.profile_path;
  in.sim = opt.sim;
  in.sim_config = opt.sim_config;
  in.table_config = opt.table_config;
  in.station_config = opt.station_config;
  in.devices_given =
      !opt.turntable_uri.empty() || !opt.magnetometer_devs.empty() || !opt.gnss_dev.empty();
  in.verify_with = opt.verify_with;
  in.need_table_limits = !opt.sim;
  OfflineCheck checked = check_offline(in);
  if (!checked.problems.empty()) {
    std::string all;
    for (const auto& p : checked.problems) all += (all.empty() ? "" : "\n") + p;
    throw ProfileError(all);
  }
  Plan plan;
  plan.profile = std::move(*checked.profile);
  if (checked.sim) {
    plan.sim_config = std::move(*checked.sim);
    // The simulated unit stands for the one on the bench: a serial typed for a one-unit world is
    // the serial it reports (on hardware a unit that reports another is refused).
    if (opt.unit != "unknown" && opt.typed_id != "fixture" && plan.sim_config.units.size() == 1)
      plan.sim_config.units[0].serial_number = opt.unit;
  }
  if (opt.unit != "unknown")
    if (const std::string why = serial_problem(opt.unit); !why.empty())
      throw ProfileError("--unit '" + opt.unit + "': " + why);
  plan.station_file = std::move(checked.station_file);
  plan.table_config = checked.table_config;
  plan.dir = opt.out_dir;
  // symlink_status: a dangling link is there too (creating the folder through it would fail).
  if (fs::exists(fs::symlink_status(plan.dir)))
    throw ProfileError(opt.out_dir + ": the run folder already exists (never overwritten)");
  return plan;
}

void Run::prepare() {
  plan_ = plan_run(opt_);
  if (!opt_.sim) take_bench_locks();
  result_.run_dir = fs::absolute(plan_.dir).string();
  Manifest& m = manifest_;
  m.run_uuid = records::random_uuid();
  m.schema_version = records::kSchemaVersion;
  m.code_version = kCodeVersion;
  m.profile_file = fs::absolute(opt_.profile_path).string();
  m.profile_name = plan_.profile.name;
  m.profile_sha256 = plan_.profile.sha256;
  m.simulated = opt_.sim;
  m.seed = opt_.seed;
  m.unit = opt_.unit;
  m.station = opt_.station;
  m.operator_name = opt_.operator_name;
  m.host = {{"start_utc", core::utc_now()}, {"name", host_name()}};
  if (!opt_.db_path.empty()) m.host["db"] = records::target_name(opt_.db_path);  // no password
  if (!opt_.verify_with.empty()) m.verify_with = fs::absolute(opt_.verify_with).string();
  m.gzip = opt_.compress;
  m.mag_model = plan_.profile.mag.model;
  m.gnss_model = plan_.profile.gnss.model;
  make_clock();
  // A folder that cannot be written (a full disk, no permission) is the run's ERROR, recorded in
  // the database; nothing moves without a place to keep what it logs.
  try {
    fs::create_directories(plan_.dir / "raw");
    hold_running_lock();
    write_json(plan_.dir / "manifest.json", manifest_.to_json());
  } catch (const std::exception& e) {
    end(Outcome::kError, std::string("the run folder cannot be written: ") + e.what());
  }
}

// One owner per bench: the turntable and every port this run will open, locked before any is
// opened (a second run is refused here, before a folder, a record or a byte on a wire).
void Run::take_bench_locks() {
  const BenchDevices d = hardware_devices();
  try {
    if (!d.turntable_uri.empty())
      locks_.emplace_back(turntable_lock_key(d.turntable_uri), "the turntable " + d.turntable_uri);
    std::set<std::string> ports(d.mag_devs.begin(), d.mag_devs.end());  // a shared line once
    if (!d.gnss_dev.empty()) ports.insert(d.gnss_dev);
    for (const auto& p : ports) locks_.emplace_back("serial:" + app::device_key(p), "port " + p);
  } catch (const app::BusyError& e) {
    throw ProfileError(std::string(e.what()) + "; nothing was opened or sent");
  }
}

std::string turntable_lock_key(const std::string& uri) {
  const turntable::TurntableUri u = turntable::parse_turntable_uri(uri);
  if (u.can()) return "can:" + u.interface;
  if (u.rtu()) return "serial:" + app::device_key(u.device);  // the line itself, as a port
  return "modbus-tcp:" + u.host + ":" + std::to_string(u.port) + "/" + std::to_string(u.unit);
}

// While the run lives it holds an exclusive lock on RUN/.running: a manifest that says RUNNING
// with that lock free belongs to a process that was killed or crashed (run_was_interrupted).
void Run::hold_running_lock() {
  const fs::path p = plan_.dir / kRunningLockFile;
  running_fd_ = ::open(p.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (running_fd_ < 0 || ::flock(running_fd_, LOCK_EX | LOCK_NB) != 0)
    throw core::io_error(p.string(), "cannot hold the run's lock");
}

void Run::release_running_lock() {
  if (running_fd_ < 0) return;
  ::unlink((plan_.dir / kRunningLockFile).c_str());
  ::close(running_fd_);
  running_fd_ = -1;
}

// The time base: lockstep virtual time in simulation (the outcome depends on the inputs only), the
// host's monotonic clock on hardware. A stalled lockstep clock aborts the run with who held it.
void Run::make_clock() {
  if (!opt_.sim) {
    clock_ = std::make_unique<core::WallClock>(1.0);
  } else if (opt_.wall_clock_scale > 0) {
    clock_ = std::make_unique<core::WallClock>(opt_.wall_clock_scale);
  } else {
    core::LockstepClock::Options co;
    co.pace = opt_.time_scale;
    co.on_stall = [stop = stop_](const std::string& why) { stop->request(why); };
    clock_ = std::make_unique<core::LockstepClock>(co);
  }
  engine_ = std::make_unique<core::Member>(*clock_, "run engine");
  changed_ = std::make_unique<core::Condition>(*clock_);
}

// ---- connect: simulated world, turntable, heartbeat; limits before anything moves

BenchDevices Run::hardware_devices() const {
  BenchDevices d{opt_.turntable_uri, opt_.gnss_dev, opt_.magnetometer_devs, {}, {}};
  d.mag_bauds.assign(d.mag_devs.size(), opt_.mag_baud);
  d.mag_ids.assign(d.mag_devs.size(), -1);
  if (plan_.station_file) {  // the station file names the bench's devices (checked in prepare)
    d.turntable_uri = plan_.station_file->turntable_uri;
    d.gnss_dev = plan_.station_file->gnss_port;
    for (const auto& m : plan_.station_file->magnetometers) {
      d.mag_devs.push_back(m.port.device);
      d.mag_bauds.push_back(m.port.baud);
      d.mag_ids.push_back(m.port.device_id);
    }
  }
  return d;
}

void Run::connect() {
  stage("connect");
  core::Clock& clock = *clock_;
  session_.field = std::make_unique<analysis::ReferenceField>(app::magnetic_dir());
  // With --sim the devices are the simulated world's, and a station file gives the run its ID.
  BenchDevices dev = opt_.sim ? BenchDevices{} : hardware_devices();
  if (plan_.station_file) {
    if (opt_.station == "unknown") manifest_.station = plan_.station_file->station;
    manifest_.station_config = plan_.station_file->file;
    typed_id_ = plan_.station_file->typed_id;
  }
  auto& [turntable_uri, gnss_dev, mag_devs, mag_bauds, mag_ids] = dev;
  if (opt_.sim) {
    manifest_.sim_config = plan_.sim_config.file;
    // What the simulated receiver moves at: the truth for eq 2's flight path (analysis).
    const auto& site = plan_.sim_config.site;
    manifest_.gnss_truth_ned_mps = {site.vn_mps, site.ve_mps, -site.vu_mps};
    manifest_.clock = clock.is_virtual()
                          ? nlohmann::json{{"kind", "lockstep"}, {"pace", opt_.time_scale}}
                          : nlohmann::json{{"kind", "wall"}, {"scale", opt_.wall_clock_scale}};
    // --sim with --turntable can://IF: the simulated drives serve on that CAN bus.
    session_.world = std::make_unique<SimWorld>(plan_.sim_config, clock, *session_.field, opt_.seed,
                                                opt_.turntable_uri);
    session_.world->start();
    if (opt_.on_sim_started) opt_.on_sim_started(*session_.world);
    for (const auto& ev : opt_.sim_events) {
      session_.sim_events.push_back(std::make_unique<core::Timer>(
          clock, "sim event", [&w = *session_.world, fn = ev.fn] { fn(w); }));
      session_.sim_events.back()->arm(ev.t_s);
    }
    turntable_uri = session_.world->turntable_uri();
    for (size_t i = 0; i < session_.world->magnetometers(); ++i) {
      mag_devs.push_back(session_.world->magnetometer_path(i));
      mag_bauds.push_back(plan_.sim_config.units[i].baud);
      mag_ids.push_back(session_.world->magnetometer_bus_id(i));
    }
    gnss_dev = session_.world->gnss_path();
  }
  if (mag_devs.empty()) throw ProfileError("no magnetometer: give --hmr2300r DEV");
  const auto& model = sensors::magnetometer_model(plan_.profile.mag.model);
  // A port once, or a shared line whose units each have their own ID.
  std::map<std::string, std::set<int>> on_port;
  for (size_t i = 0; i < mag_devs.size(); ++i) {
    auto& ids = on_port[mag_devs[i]];
    const bool shared = mag_ids[i] >= 0;
    if ((!ids.empty() && (!shared || ids.count(-1))) || !ids.insert(mag_ids[i]).second)
      throw ProfileError("magnetometer port " + mag_devs[i] +
                         " given twice (one unit a port, or units with their own IDs on a bus)");
  }
  session_.layout.emplace(plan_.dir, mag_devs.size());
  for (size_t i = 0; i < mag_devs.size(); ++i) {
    auto u = std::make_unique<UnitRun>();
    u->index = i;
    u->port = {mag_devs[i], i < mag_bauds.size() ? mag_bauds[i] : opt_.mag_baud, mag_ids[i]};
    u->rate_hz = plan_.profile.mag.rate_hz;
    if (mag_ids[i] >= 0) {                    // on a shared line: with the other units of that line
      const std::string& port = mag_devs[i];  // clang 14 captures no structured binding
      auto it = std::find_if(session_.lines.begin(), session_.lines.end(),
                             [&](const auto& l) { return l->device == port; });
      if (it == session_.lines.end()) {
        session_.lines.push_back(std::make_unique<LineRun>());
        session_.lines.back()->device = mag_devs[i];
        it = session_.lines.end() - 1;
      }
      u->line = static_cast<int>(it - session_.lines.begin());
      u->on_line = (*it)->units.size();
      (*it)->units.push_back(u.get());
    }
    u->raw = std::make_unique<RawRecorder>(session_.layout->first_capture(i, model.name));
    session_.units.push_back(std::move(u));
  }
  capture_.units.resize(session_.units.size());  // what each will send (teardown reads them all)
  nlohmann::json devs = {{"turntable", turntable_uri}, {plan_.profile.gnss.model, gnss_dev}};
  devs["magnetometers"] = mag_devs;
  if (session_.layout->one_unit()) devs[model.name] = mag_devs[0];
  manifest_.host["devices"] = devs;
  std::string line = "connecting: turntable " + turntable_uri + ", ";
  for (const auto& d : mag_devs) line += model.display + " " + d + ", ";
  line += "BN-250 " + gnss_dev;
  emit([&](RunObserver& o) { o.on_line(line); });
  // Real hardware: the lab's own envelope was checked in prepare, before a folder existed.
  if (!plan_.table_config.empty())
    manifest_.table_config = fs::absolute(plan_.table_config).string();
  session_.table = turntable::make_turntable_client(turntable_uri, &clock);
  session_.table->connect(kWatchdog_s);  // the controller stops the table if the bench is silent
  session_.heartbeat = std::make_unique<turntable::Heartbeat>(*session_.table, clock, 0.2);
  for (int a = 0; a < 3; ++a) {
    const auto& l = session_.table->limits()[a];
    char window[64] = "continuous";
    if (!l.continuous)
      std::snprintf(window, sizeof window, "[%.3f, %.3f] deg", l.min_deg, l.max_deg);
    char b[200];
    std::snprintf(b, sizeof b,
                  "table limits read from the controller, %s: %s, rate %.3f deg/s, acceleration "
                  "%.3f deg/s^2",
                  turntable::kAxisNames[a], window, l.max_rate_dps, l.max_accel_dps2);
    detail(b);
  }
  // Limits are checked before anything moves: a profile beyond them is refused with its step.
  check_against_limits(plan_.profile, session_.table->limits());
  if (!opt_.sim && !opt_.confirm_motion(plan_.profile, turntable_uri))
    throw Abort("motion not confirmed by the operator: nothing moved");
  session_.gnss_dev = gnss_dev;
}

// ---- configure sensors: each unit identified by the serial number it reports

void Run::configure_sensors() {
  stage("configure sensors");
  core::Clock& clock = *clock_;
  const auto& model = sensors::magnetometer_model(plan_.profile.mag.model);
  std::set<std::string> serials;
  std::vector<Manifest::Unit> units;
  // Units on shared lines: identified and set for polling, one line at a time.
  for (auto& lp : session_.lines) {
    LineRun& line = *lp;
    if (!model.open_bus)
      throw ProfileError(model.display + " units cannot share a line (" + line.device + ")");
    std::vector<int> ids;
    std::vector<sensors::RawSink> sinks;
    for (UnitRun* u : line.units) {
      ids.push_back(u->port.device_id);
      RawRecorder& raw = *u->raw;
      sinks.push_back([&raw](const uint8_t* d, size_t n, double t) { raw.write(d, n, t); });
    }
    line.bus = model.open_bus(line.device, line.units[0]->port.baud, ids, clock, sinks);
    const auto reported = line.bus->identify();
    // Continuous output from several units would collide on the pair: each is polled in turn,
    // as often as the line's baud rate allows (and no more often than the profile asks).
    const double round_s = static_cast<double>(line.units.size()) * line.bus->poll_time_s();
    line.rate_hz =
        std::max(1, std::min(plan_.profile.mag.rate_hz, static_cast<int>(1.0 / round_s)));
    line.bus->configure(plan_.profile.mag, line.rate_hz);
    for (size_t k = 0; k < line.units.size(); ++k) {
      line.units[k]->serial = reported[k];
      line.units[k]->rate_hz = line.rate_hz;
    }
    char b[240];
    std::snprintf(b, sizeof b,
                  "%s: %zu units polled by device ID, %d samples/s each (%.1f ms of line time a "
                  "poll at %d baud; the profile asks %d)",
                  line.bus->describe().c_str(), line.units.size(), line.rate_hz,
                  line.bus->poll_time_s() * 1000, line.units[0]->port.baud,
                  plan_.profile.mag.rate_hz);
    emit([&](RunObserver& o) { o.on_line(b); });
  }
  // A unit as a refusal names it: its driver's words, or (polled on a line, no driver of its own)
  // the line's and its ID.
  auto unit_name = [&](const UnitRun& u) {
    if (u.mag) return u.mag->describe();
    return model.display + " #" + std::to_string(u.port.device_id) + " on RS-485 line " +
           session_.lines.at(static_cast<size_t>(u.line))->device;
  };
  for (size_t i = 0; i < session_.units.size(); ++i) {
    UnitRun& u = *session_.units[i];
    RawRecorder& raw = *u.raw;
    if (u.line < 0) {
      u.mag = model.open(u.port, clock,
                         [&raw](const uint8_t* d, size_t n, double t) { raw.write(d, n, t); });
      u.serial = u.mag->identify();
    }
    if (const std::string why = serial_problem(u.serial); !why.empty())
      throw ProfileError(unit_name(u) + " reports a serial number it cannot be known by: " + why);
    if (!serials.insert(u.serial).second)
      throw ProfileError(unit_name(u) + " reports serial number " + u.serial +
                         ", as another unit on this run does: two units cannot be told apart");
    u.dir = session_.layout->unit_dir(u.serial);
    if (const fs::path to = session_.layout->unit_capture(u.serial, model.name);
        to != session_.layout->first_capture(i, model.name))
      u.raw->move_to(to);
    if (u.mag) u.mag->configure(plan_.profile.mag);
    Manifest::Unit mu;
    mu.serial = u.serial;
    mu.model = model.name;
    mu.dir = session_.layout->unit_dir_name(u.serial);
    mu.rate_hz = u.rate_hz;
    if (u.line >= 0) mu.line_device_id = u.port.device_id;
    units.push_back(std::move(mu));
    const std::string port =
        u.line >= 0 ? u.port.device + " #" + std::to_string(u.port.device_id) : u.port.device;
    emit([&](RunObserver& o) { o.on_unit_identified(i + 1, u.serial, port); });
  }
  manifest_.units = units;
  for (const auto& u : units) detail("unit identified: " + u.to_json().dump());
  manifest_.mag_format = plan_.profile.mag.format;
  manifest_.mag_rate_hz = plan_.profile.mag.rate_hz;
  // The unit is what it says it is: a typed or scanned serial that disagrees is refused before
  // anything moves (unless the station declares typed values fixture or batch IDs).
  if (opt_.unit != "unknown") {
    const std::string typed_id = opt_.typed_id == "fixture" ? "fixture" : typed_id_;
    const bool one = session_.units.size() == 1;
    if (one && typed_id == "serial" && opt_.unit != session_.units[0]->serial)
      throw ProfileError(unit_name(*session_.units[0]) + " reports serial number " +
                         session_.units[0]->serial + ", not '" + opt_.unit +
                         "' as typed: scan or type the unit's own serial, or let a station file "
                         "declare typed values fixture IDs (typed_id: fixture)");
    if (!one || typed_id == "fixture") manifest_.fixture_id = opt_.unit;
  }
  session_.gnss_raw = std::make_unique<RawRecorder>(plan_.dir / gnss_capture_file(plan_.profile));
  RawRecorder& graw = *session_.gnss_raw;
  session_.gnss = sensors::gnss_model(plan_.profile.gnss.model)
                      .open(session_.gnss_dev, opt_.gnss_baud, clock,
                            [&graw](const uint8_t* d, size_t n, double t) { graw.write(d, n, t); });
  std::vector<sensors::GnssFix> during;
  session_.gnss->configure(plan_.profile.gnss, during);
  capture_.fixes.insert(capture_.fixes.end(), during.begin(), during.end());
  manifest_.gnss = {plan_.profile.gnss.rate_hz, session_.gnss->baud(), plan_.profile.gnss.output};
}

// ---- start logging: the table poller, one stream logger per device

void Run::start_logging() {
  stage("start logging");
  core::Clock& clock = *clock_;
  capture_.poll_log = std::make_unique<TablePollLog>((plan_.dir / "raw/table_polls.csv").string());
  // Samples grow in place, reserved from the profile's nominal length with a margin:
  // pages are touched only as samples come, where a vector that doubles holds both copies at once
  // (an 8 h run's 140 MB of samples twice). Capped: beyond a day the vector grows as before.
  const double expected_s = 1.25 * plan_.profile.nominal_duration_s() + 60;
  auto expected = [&](double rate_hz) {
    return static_cast<size_t>(std::min(expected_s, 86400.0) * rate_hz);
  };
  for (auto& up : session_.units) capture_.units[up->index].samples.reserve(expected(up->rate_hz));
  poller_ = core::Thread(clock, "turntable poller", [this] { poll_table(); });
  for (auto& lp : session_.lines) {
    LineRun& line = *lp;
    line.bus->start();
    for (size_t k = 0; k < line.units.size(); ++k)
      capture_.units[line.units[k]->index].stream_start = line.bus->stream_start_offset(k);
    line.poller =
        core::Thread(clock, "RS-485 poller " + line.device, [this, &line] { poll_line(line); });
  }
  std::vector<StreamLogger::Stream> streams;
  for (auto& up : session_.units) {
    UnitRun& u = *up;
    if (!u.mag) continue;  // polled on its line
    u.mag->start();
    UnitCapture& c = capture_.units[u.index];
    c.stream_start = u.mag->stream_start_offset();
    streams.push_back(StreamLogger::of<sensors::Magnetometer, sensors::MagSample>(
        sensors::magnetometer_model(plan_.profile.mag.model).display + " " + u.serial + " on " +
            u.port.device,
        *u.mag, kMagSilence_s,
        [this, &u, &c](std::vector<sensors::MagSample>& got) {
          {
            std::lock_guard<std::mutex> g(m_);
            c.samples.insert(c.samples.end(), got.begin(), got.end());
          }
          emit([&](RunObserver& o) { o.on_mag(u.serial, got); });
        },
        [this, &u](const std::string& why) { unit_failed(u, why); }));
  }
  streams.push_back(StreamLogger::of<sensors::Gnss, sensors::GnssFix>(
      "BN-250", *session_.gnss, kGnssSilence_s,
      [this](std::vector<sensors::GnssFix>& got) {
        {
          std::lock_guard<std::mutex> g(m_);
          capture_.fixes.insert(capture_.fixes.end(), got.begin(), got.end());
        }
        emit([&](RunObserver& o) { o.on_gnss(got); });
      },
      [this](const std::string& why) { fail(why); }));
  logger_ = std::make_unique<StreamLogger>(clock, std::move(streams));
  note_captures(capture_);
  // Still RUNNING; names what to recover from.
  write_json(plan_.dir / "manifest.json", manifest_.to_json());
}

void Run::poll_table() {
  core::Clock& clock = *clock_;
  double next = clock.now_s();
  uint64_t signature = 0;
  while (logging_) {
    try {
      const auto s = session_.table->poll();
      const double t_rx = clock.now_s();
      TableSample ts{t_rx, s.controller_time_s, {}, {}, {}};
      uint64_t sig = 0;  // what the engine waits on: status, mode, at rest, at the target
      for (int a = 0; a < 3; ++a) {
        ts.pos_deg[a] = s.axes[a].position_deg;
        ts.rate_dps[a] = s.axes[a].rate_dps;
        ts.target_deg[a] = s.axes[a].target_deg;
        const auto& f = s.axes[a].flags;
        sig = sig * 1000003 +
              (f.enabled | f.moving << 1 | f.in_position << 2 | f.fault << 3 | f.homed << 4) * 16u +
              static_cast<unsigned>(s.axes[a].mode);
        sig = sig * 4 + (s.axes[a].rate_dps == 0) * 2u +
              (std::abs(s.axes[a].position_deg - s.axes[a].target_deg) < 0.01);
        if (s.axes[a].faulted()) {
          const std::string detail = session_.table->fault_detail(a);
          fail(std::string("turntable ") + turntable::kAxisNames[a] +
               " axis fault: " + turntable::fault_name(s.axes[a].fault) +
               (detail.empty() ? "" : " (" + detail + ")"));
        }
      }
      // The watchdog is what stops the table if this process dies: anyone who changes it (or
      // takes remote control away) leaves the table able to move unattended, so the run stops.
      if (s.table.watchdog_timeout_s >= 0 &&
          std::abs(s.table.watchdog_timeout_s - kWatchdog_s) > 5e-4) {
        char b[96];
        std::snprintf(b, sizeof b, "armed %.3f s, now %s", kWatchdog_s,
                      s.table.watchdog_timeout_s == 0
                          ? "off"
                          : (std::to_string(s.table.watchdog_timeout_s) + " s").c_str());
        fail(std::string("turntable: its watchdog was changed behind the run's back (") + b +
             "): another client wrote to " + session_.table->describe() +
             "; the table was stopped");
      } else if (!s.table.remote) {
        fail(
            "turntable: remote mode was switched off behind the run's back (another client, or "
            "the controller's panel): the table was stopped");
      }
      if (capture_.poll_log) capture_.poll_log->write(ts);
      emit([&](RunObserver& o) { o.on_table(t_rx, ts.pos_deg); });
      std::lock_guard<std::mutex> g(m_);
      last_poll_ok_s_ = t_rx;
      capture_.last_poll = ts, ++capture_.n_table_polls;  // all of them are in capture_.poll_log
      latest_ = s;
      const bool after_command = wake_after_command_ && t_rx > command_t_s_;
      if (after_command) wake_after_command_ = false;
      if (sig != signature || after_command) changed_->notify_all();
      signature = sig;
    } catch (const std::exception& e) {
      fail(std::string("turntable link lost: ") + e.what());
      return;
    }
    next = std::max(next + kTablePollPeriod_s, clock.now_s());
    clock.sleep_until_s(next);
  }
}

// Each unit of a shared line in turn, on a fixed grid: unit k of round r at t0 + r/rate + k*poll.
void Run::poll_line(LineRun& line) {
  core::Clock& clock = *clock_;
  const double t0 = clock.now_s(), period = 1.0 / line.rate_hz, poll_s = line.bus->poll_time_s();
  std::vector<double> last(line.units.size(), t0);
  std::vector<sensors::MagSample> got;
  const auto& model = sensors::magnetometer_model(plan_.profile.mag.model);
  for (uint64_t round = 0; logging_; ++round) {
    for (size_t k = 0; k < line.units.size() && logging_; ++k) {
      const double t = t0 + static_cast<double>(round) * period + static_cast<double>(k) * poll_s;
      clock.sleep_until_s(t);
      UnitRun& u = *line.units[k];
      UnitCapture& c = capture_.units[u.index];
      if (!logging_ || !c.failure.empty()) continue;
      got.clear();
      try {
        line.bus->poll(k, t + poll_s, got);
      } catch (const std::exception& e) {
        for (UnitRun* v : line.units) unit_failed(*v, line.bus->describe() + " lost: " + e.what());
        return;
      }
      if (!got.empty()) {
        last[k] = clock.now_s();
        {
          std::lock_guard<std::mutex> g(m_);
          c.samples.insert(c.samples.end(), got.begin(), got.end());
        }
        emit([&](RunObserver& o) { o.on_mag(u.serial, got); });
      } else if (clock.now_s() - last[k] >= kMagSilence_s) {
        unit_failed(u, model.display + " " + u.serial + " (ID " + std::to_string(u.port.device_id) +
                           " on " + line.device + ") silent for 1 s");
      }
    }
  }
}

void Run::fail(const std::string& why) {
  std::lock_guard<std::mutex> g(m_);
  if (failure_.empty()) failure_ = why;
  changed_->notify_all();
}

std::string Run::failed() {
  std::lock_guard<std::mutex> g(m_);
  return failure_;
}

void Run::unit_failed(UnitRun& u, const std::string& why) {
  bool all = true;
  {
    std::lock_guard<std::mutex> g(m_);
    capture_.units[u.index].failure = why;
    for (const auto& c : capture_.units) all = all && !c.failure.empty();
  }
  emit([&](RunObserver& o) { o.on_unit_failed(u.serial, why); });
  // One unit alone, every unit, or a profile that says so: the run stops.
  if (all || plan_.profile.on_unit_failure == "abort") fail(why);
}

// ---- waiting on the table

void Run::check_abort() {
  if (stop_->requested()) throw Abort(stop_->reason());
  if (auto f = failed(); !f.empty()) throw Abort(f);
  if (session_.heartbeat && session_.heartbeat->failed())
    throw Abort("turntable link lost: " + session_.heartbeat->error());
  if (const double silent = link_silence_s(); silent > 1.0) {
    // Silence is the link's fault only if the controller does not answer now: a process that was
    // held up (stopped, starved) finds it there, with the cause it latched meanwhile.
    std::optional<turntable::TableState> now;
    try {
      now = session_.table->poll();
    } catch (const std::exception&) {
    }
    if (!now) throw link_lost(silent);
    for (int a = 0; a < 3; ++a)
      if (now->axes[a].faulted()) {
        char b[160];
        std::snprintf(b, sizeof b,
                      "turntable %s axis fault: %s%s (the bench's polls stopped for %.1f s)",
                      turntable::kAxisNames[a], turntable::fault_name(now->axes[a].fault),
                      now->axes[a].fault == turntable::Fault::kWatchdog
                          ? ": the controller stopped the table, its watchdog unfed"
                          : "",
                      silent);
        throw Abort(b);
      }
    std::lock_guard<std::mutex> g(m_);
    last_poll_ok_s_ = clock_->now_s();  // answered: the poller resumes
  }
}

double Run::link_silence_s() {
  std::lock_guard<std::mutex> g(m_);
  return !capture_.last_poll ? 0.0 : clock_->now_s() - last_poll_ok_s_;
}

Abort Run::link_lost(double silent_s) const {
  char b[64];
  std::snprintf(b, sizeof b, "%.1f", silent_s);
  return Abort("turntable link lost: no reply from " + session_.table->describe() + " for " + b +
               " s");
}

void Run::wait_event(double t_end) {
  // A change of the table's state or a failure, until t_end at the latest; at least every 0.25 s
  // so Ctrl-C is seen.
  std::unique_lock<std::mutex> lk(m_);
  changed_->wait_until(lk, std::min(t_end, clock_->now_s() + 0.25));
}

void Run::wait_until_s(double t_end) {
  while (clock_->now_s() < t_end) {
    check_abort();
    wait_event(t_end);
  }
  check_abort();
}

void Run::commanded() {
  std::lock_guard<std::mutex> g(m_);
  command_t_s_ = clock_->now_s();
  wake_after_command_ = true;
}

std::optional<turntable::TableState> Run::fresh_state() {
  std::lock_guard<std::mutex> g(m_);
  if (!capture_.last_poll || !(capture_.last_poll->t_rx_s > command_t_s_)) return std::nullopt;
  return latest_;
}

void Run::wait_in_position(const std::array<double, 3>& target, double timeout_s,
                           const std::string& what) {
  const double t_end = clock_->now_s() + timeout_s;
  while (true) {
    check_abort();
    if (const auto s = fresh_state()) {
      bool ok = true;
      for (int a = 0; a < 3; ++a)
        ok = ok && s->axes[a].in_position() && std::abs(s->axes[a].position_deg - target[a]) < 0.01;
      if (ok) return;
    }
    if (clock_->now_s() >= t_end) {
      if (const double silent = link_silence_s(); silent > 0.1) throw link_lost(silent);
      char b[200];
      std::snprintf(b, sizeof b, ": the table did not reach its target within %.1f s", timeout_s);
      throw Abort(what + b);
    }
    wait_event(t_end);
  }
}

// ---- home and the steps

void Run::home() {
  stage("home");
  emit([](RunObserver& o) { o.on_line("homing"); });
  commanded();
  for (int a = 0; a < 3; ++a) {
    AxisCommand c;
    c.command = Command::kHome;
    session_.table->command(a, c);
  }
  // Homing runs at half the maximum rate and acceleration of each axis.
  double home_s = 2.0;
  std::optional<turntable::TableState> s;
  {
    std::lock_guard<std::mutex> g(m_);
    s = latest_;
  }
  for (int a = 0; a < 3; ++a) {
    const auto& l = session_.table->limits()[a];
    const double from = s ? s->axes[a].position_deg : 0.0;
    home_s = std::max(home_s, move_time_s(from, l.max_rate_dps / 2, l.max_accel_dps2 / 2));
  }
  wait_in_position({0, 0, 0}, 1.5 * home_s + 2.0, "homing");
}

void Run::execute_step(size_t i) {
  const Step& st = plan_.profile.steps[i];
  // Counted under the lock, told after it: an observer never runs with the engine's data locked.
  std::vector<std::pair<size_t, uint64_t>> counts;
  {
    std::lock_guard<std::mutex> g(m_);
    for (const auto& u : session_.units)
      counts.emplace_back(capture_.units[u->index].samples.size(),
                          u->mag ? u->mag->stats().dropped_bytes : 0);
  }
  for (size_t k = 0; k < session_.units.size(); ++k)
    emit([&](RunObserver& o) {
      o.on_samples(session_.units[k]->serial, counts[k].first, counts[k].second);
    });
  const std::string label = step_label(st);
  const double t = clock_->now_s(), total = plan_.profile.nominal_duration_s();
  emit([&](RunObserver& o) { o.on_step(i + 1, plan_.profile.steps.size(), label, t, total); });
  capture_.step_starts.push_back({i + 1, st.line, label, t, step_kind_name(st.kind)});
  check_abort();
  const std::string where = plan_.profile.file + ":" + std::to_string(st.line) + ": ";
  switch (st.kind) {
    case Step::Kind::kMove: {
      double t_move = 0;
      commanded();
      for (int a = 0; a < 3; ++a) {
        AxisCommand c;
        c.command = Command::kMove;
        c.target_deg = st.target_deg[a];
        c.rate_dps = st.rate_dps;
        c.accel_dps2 = st.accel_dps2;
        session_.table->command(a, c);
        t_move =
            std::max(t_move, move_time_s(st.target_deg[a] - at_[a], st.rate_dps, st.accel_dps2));
      }
      wait_in_position(st.target_deg, 1.5 * t_move + 2.0, where + "move");
      at_ = st.target_deg;
      break;
    }
    case Step::Kind::kHold:
      wait_until_s(clock_->now_s() + st.duration_s);
      break;
    case Step::Kind::kRate: {
      session_.table->command(
          st.axis,
          {.command = Command::kRate, .rate_dps = st.rate_dps, .accel_dps2 = st.accel_dps2});
      wait_until_s(clock_->now_s() + st.duration_s);
      commanded();
      session_.table->command(st.axis, {.command = Command::kStop, .accel_dps2 = st.accel_dps2});
      // At rest where it stopped; the next move is absolute.
      const double t_end = clock_->now_s() + std::abs(st.rate_dps) / st.accel_dps2 + 2.0;
      while (true) {
        check_abort();
        const auto s = fresh_state();
        if (s && s->axes[st.axis].mode == turntable::Mode::kIdle &&
            s->axes[st.axis].rate_dps == 0) {
          at_[st.axis] = s->axes[st.axis].position_deg;
          break;
        }
        if (clock_->now_s() >= t_end) throw Abort(where + "rate: the axis did not stop");
        wait_event(t_end);
      }
      break;
    }
    case Step::Kind::kSine: {
      session_.table->command(st.axis, {.command = Command::kSine,
                                        .target_deg = st.offset_deg,
                                        .amplitude_deg = st.amplitude_deg,
                                        .frequency_hz = st.frequency_hz});
      wait_until_s(clock_->now_s() + st.duration_s);
      // Back to the offset so the next step starts from a known place.
      const auto& lim = session_.table->limits()[st.axis];
      commanded();
      session_.table->command(st.axis, {.command = Command::kMove,
                                        .target_deg = st.offset_deg,
                                        .rate_dps = lim.max_rate_dps,
                                        .accel_dps2 = lim.max_accel_dps2});
      std::array<double, 3> tgt = at_;
      tgt[st.axis] = st.offset_deg;
      wait_in_position(tgt, 10.0, where + "sine return");
      at_ = tgt;
      break;
    }
  }
}

// ---- teardown: always; the table stops first

void Run::teardown() {
  stage("teardown");
  if (session_.table) session_.table->stop_all();
  for (auto& u : session_.units)
    if (u->mag) u->mag->stop();
  logging_ = false;
  if (logger_) logger_->stop();
  for (auto& l : session_.lines) l->poller.join();
  poller_.join();
  session_.heartbeat.reset();
  if (session_.table)
    session_.table->release();  // the next run finds the controller as this one found it
  session_.sim_events.clear();
  for (auto& u : session_.units)
    if (u->mag) capture_.units[u->index].stats = u->mag->stats();
  for (auto& l : session_.lines)
    if (l->bus)
      for (size_t k = 0; k < l->units.size(); ++k)
        capture_.units[l->units[k]->index].stats = l->bus->stats(k);
  if (session_.gnss) {
    // The epoch still open when logging stopped, as replay ends a capture.
    session_.gnss->flush(capture_.fixes);
    capture_.gnss_stats = session_.gnss->stats();
  }
  simulated_s_ = clock_->now_s();
  // What the simulated units had sent when logging stopped (a sample still in a unit's UART at
  // ESC was never sent; one that arrives while the devices are given back is not this run's).
  if (session_.world)
    for (size_t i = 0; i < session_.units.size() && i < session_.world->magnetometers(); ++i)
      capture_.units[i].sent = session_.world->magnetometer(i).samples_sent();
  // The devices back as this run found them (stored settings, saved configuration), outside the
  // captures: the next unit of a shift finds the bench as the first did.
  for (auto& u : session_.units)
    if (u->raw) u->raw->close();
  if (session_.gnss_raw) session_.gnss_raw->close();
  release_devices();
  if (session_.world) session_.world->stop();
  engine_.reset();
  live_wall_s_ =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start_).count();
}

// The devices given back side by side, each port closed once its device is back: a port nobody
// reads any more must not hold a lockstep clock's time while another device is given back.
void Run::release_devices() {
  std::mutex m;
  core::Condition done(*clock_);
  size_t left = 0;
  std::vector<core::Thread> threads;
  auto give_back = [&](std::string name, std::function<void()> body) {
    {
      std::lock_guard<std::mutex> g(m);
      ++left;
    }
    threads.emplace_back(*clock_, "give back " + name, [&, body = std::move(body)] {
      body();
      std::lock_guard<std::mutex> g(m);
      --left;
      done.notify_all();
    });
  };
  for (auto& u : session_.units)
    if (u->mag)
      give_back(u->serial, [&u] {
        u->mag->release();
        u->mag.reset();
      });
  for (auto& l : session_.lines)
    if (l->bus)
      give_back(l->device, [&l] {
        l->bus->release();
        l->bus.reset();
      });
  if (session_.gnss)
    give_back("receiver", [this] {
      session_.gnss->release();
      session_.gnss.reset();
    });
  std::unique_lock<std::mutex> lk(m);
  done.wait_until(lk, core::kNever, [&] { return left == 0; });
}

// ---- write files: the run's artefacts (replay reads them again)

WrittenRun Run::write_files(Capture capture) {
  stage("write files");
  WrittenRun written;
  std::vector<size_t> sample_counts(session_.units.size(), 0);
  try {
    // Table truth on the host's time base: controller time + the least observed link delay.
    // From the poll log rather than held polls: a long run's polls (88 bytes each, 25 a second)
    // are not in memory beside the table they become. Closed first: the poller has stopped
    // (teardown), every poll is in it; there is none if the run never started logging.
    capture.poll_log.reset();
    const fs::path poll_log = plan_.dir / "raw/table_polls.csv";
    app::Table tab =
        fs::exists(poll_log) ? table_of_poll_log(poll_log.string()) : table_of_polls({});
    app::write_csv(derived_csv(plan_.dir.string(), "table.csv", opt_.compress), tab);
    written.table = app::as_written(std::move(tab));
    write_gnss_file(plan_.dir.string(), capture.fixes);
    write_steps((plan_.dir / "steps.csv").string(), capture.step_starts);  // the report's timeline
    std::vector<std::string> errors(session_.units.size());
    for_each_unit_in_parallel(session_.units.size(), [&](size_t i) {
      UnitRun& u = *session_.units[i];
      if (u.dir.empty()) return;  // not accepted as a unit of the run: nothing of it to write
      try {
        fs::create_directories(u.dir);
        auto& samples = capture.units[i].samples;
        sample_counts[i] =
            write_mag_files(u.dir.string(), samples, u.rate_hz, written.table, opt_.compress);
        // The analysis reads mag.csv: a long run's samples need not be held beside it.
        std::vector<sensors::MagSample>().swap(samples);
      } catch (const std::exception& e) {
        errors[i] = e.what();
      }
    });
    app::release_freed_memory();  // the samples: the analysis holds less, in other shapes
    for (const auto& e : errors)
      if (!e.empty()) throw Error(e);
  } catch (const std::exception& e) {
    end(Outcome::kError, std::string("writing the run's files: ") + e.what());
  }
  manifest_.simulated_seconds = simulated_s_;
  for (size_t i = 0; i < session_.units.size(); ++i) {
    const UnitRun& u = *session_.units[i];
    const UnitCapture& c = capture.units[i];
    if (u.dir.empty()) continue;
    nlohmann::json counts = {{"mag_samples", std::max(sample_counts[i], c.samples.size())},
                             {"mag_dropped_bytes", c.stats.dropped_bytes},
                             {"mag_resyncs", c.stats.resyncs},
                             {"mag_lines_skipped", c.stats.lines_skipped}};
    if (session_.world) counts["mag_samples_sent"] = c.sent;
    if (manifest_.units && i < manifest_.units->size()) {
      auto& mu = (*manifest_.units)[i];
      mu.counts = counts;
      mu.failure = c.failure;
    }
    written.units.push_back({u.serial, u.dir, u.rate_hz, std::move(counts), c.failure});
  }
  note_captures(capture);
  manifest_.counts = {{"gnss_fixes", capture.fixes.size()},
                      {"gnss_bad_checksum", capture.gnss_stats.bad_checksum},
                      {"table_polls", capture.n_table_polls}};
  detail("counts: " + manifest_.counts_json().dump());
  written.fixes = std::move(capture.fixes);
  return written;
}

// Where each capture is and where its stream starts: in the manifest from the start of logging on,
// so that a run whose process dies can be recovered from what it names.
void Run::note_captures(const Capture& capture) {
  for (size_t i = 0; manifest_.units && i < session_.units.size() && i < manifest_.units->size();
       ++i) {
    const UnitRun& u = *session_.units[i];
    (*manifest_.units)[i].raw =
        Manifest::Capture{RunLayout::capture_file(plan_.profile.mag.model),
                          u.raw ? u.raw->bytes() : 0, capture.units[u.index].stream_start};
  }
  manifest_.gnss_raw = Manifest::Capture{
      gnss_capture_file(plan_.profile), session_.gnss_raw ? session_.gnss_raw->bytes() : 0, {}};
}

// ---- analyse: each unit on its own; the run's verdict is the worst unit's

namespace {

/// What every unit's analysis shares.
struct SharedInputs {
  const Profile& profile;
  const RunLayout& layout;
  const nlohmann::json& manifest;         // as written with the files
  const app::Table& table;                // the truth
  const analysis::ReferenceField* field;  // loaded in connect, which every unit has passed
  std::optional<GnssSite> site;           // where the reference field is; none: site_error says why
  std::string site_error;
  std::optional<Outcome> ended;  // the run ended before its verdict (why: ended_why)
  std::string ended_why;
};

nlohmann::json unanalysed(Outcome outcome, const std::string& reason) {
  return {{"verdict", core::name(outcome)},
          {"reason", reason},
          {"measurements", nlohmann::json::array()}};
}

/// One unit's result: its analysis, or why it has none (the run ended early, or the unit stopped
/// sending before the end). A stopped unit of several gets its own results.json saying so; a
/// failure to write it is `unwritten`, a warning that ends nothing.
UnitResult unit_result(const WrittenRun::Unit& u, const SharedInputs& in, std::string& unwritten) {
  UnitResult r;
  r.serial = u.serial;
  r.dir = fs::absolute(u.dir).string();
  if (in.ended || !u.failure.empty()) {
    r.verdict = in.ended.value_or(Outcome::kAborted);
    r.reason = in.ended ? in.ended_why : u.failure;
    r.results = unanalysed(r.verdict, r.reason);
    if (in.layout.unit_results_apart()) try {
        write_json(u.dir / "results.json", r.results);
      } catch (const std::exception& e) {
        unwritten = e.what();
      }
    return r;
  }
  try {
    if (!in.site) throw Error(in.site_error);
    if (!in.field) throw Error("no reference field model loaded");
    nlohmann::json ctx = in.layout.unit_context(in.manifest, u.serial);
    ctx["outcome"] = "ANALYSING";
    r.results = analyze_unit(
        UnitInput{(u.dir / "mag.csv").string(), in.table, *in.site, *in.field, u.counts, u.rate_hz},
        in.profile, ctx, u.dir.string());
    r.verdict = core::outcome_or_error(r.results.at("verdict").get<std::string>());
    r.reason = r.results.value("reason", "");
  } catch (const std::exception& e) {
    r.verdict = Outcome::kError;
    r.reason = std::string("analysis: ") + e.what();
    r.results = unanalysed(r.verdict, r.reason);
  }
  return r;
}

/// The calibration's quality gates in the measurements' form (marked as gates): a page or log
/// shows what judged the fit beside what judged the unit.
std::vector<nlohmann::json> gate_measurements(const nlohmann::json& results) {
  std::vector<nlohmann::json> out;
  const nlohmann::json& cal =
      results.contains("calibration") ? results["calibration"] : nlohmann::json::object();
  for (const auto& g : cal.value("gates", nlohmann::json::array())) {
    const bool pass = g.value("pass", false), info = g.value("informational", false);
    char limit[64];
    std::snprintf(limit, sizeof limit, "%s %.6g", g.value("rule", "").c_str(),
                  g.value("limit", 0.0));
    out.push_back({{"name", g.value("name", "")},
                   {"gate", true},
                   {"value", g.value("value", 0.0)},
                   {"unit", g.value("unit", "")},
                   {"limit", limit},
                   {"outcome", pass   ? "PASS"
                               : info ? "INFO"
                                      : "FAIL"},
                   {"description", info ? "calibration quality gate (informational)"
                                        : "calibration quality gate"}});
  }
  return out;
}

}  // namespace

void Run::analyse(const WrittenRun& written) {
  stage("analyse");
  // As written with the files; the analysis and the run's results read it, it changes no more here.
  const nlohmann::json manifest = manifest_.to_json();
  // A run that ended before its magnetometers were connected has no unit to place.
  const RunLayout layout = session_.layout.value_or(RunLayout(plan_.dir, 0));
  SharedInputs in{.profile = plan_.profile,
                  .layout = layout,
                  .manifest = manifest,
                  .table = written.table,
                  .field = session_.field.get(),
                  .site = std::nullopt,  // below
                  .site_error = "",
                  .ended = outcome_,
                  .ended_why = reason_};
  // The site the reference field is computed at; a run that ended early may have no dated fix,
  // which is then each unit's analysis error, never one that hides why the run ended.
  try {
    in.site = site_of_fixes(written.fixes);
  } catch (const std::exception& e) {
    in.site_error = e.what();
  }
  // Units are independent: analysed side by side, their events then published in unit order.
  std::vector<UnitResult> results(written.units.size());
  std::vector<std::string> unwritten(written.units.size());
  for_each_unit_in_parallel(written.units.size(), [&](size_t i) {
    results[i] = unit_result(written.units[i], in, unwritten[i]);
  });
  for (size_t i = 0; i < results.size(); ++i) {
    const UnitResult& u = results[i];
    if (!unwritten[i].empty())
      warn("unit " + u.serial + ": its results.json was not written: " + unwritten[i]);
    for (const auto& m : u.results.value("measurements", nlohmann::json::array()))
      emit([&](RunObserver& o) { o.on_measurement(u.serial, m); });
    for (const auto& m : gate_measurements(u.results))
      emit([&](RunObserver& o) { o.on_measurement(u.serial, m); });
    emit([&](RunObserver& o) { o.on_unit_verdict(u.serial, u.verdict, u.reason); });
  }
  result_.units = std::move(results);
  if (!outcome_) {
    const auto [verdict, why] = layout.judge(result_.units, manifest);
    end(verdict, why);
  }
  results_ =
      layout.run_results_file(result_.units, manifest, outcome_.value_or(Outcome::kError), reason_);
  try {
    write_json(plan_.dir / "results.json", results_);
  } catch (const std::exception& e) {
    warn(e.what());
  }
}

// ---- record: the manifest completed, then the observers' records

void Run::record() {
  stage("record");
  manifest_.outcome = core::name(outcome_.value_or(Outcome::kError));
  manifest_.reason = reason_;
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start_).count();
  auto& host = manifest_.host;
  host["end_utc"] = core::utc_now();
  host["wall_seconds"] = wall_s;
  host["wall_seconds_live"] = live_wall_s_;       // up to the end of teardown: without the analysis
  nlohmann::json manifest = manifest_.to_json();  // sealed: with its files' digests
  try {
    seal_manifest(plan_.dir.string(), manifest);
    write_json(plan_.dir / "manifest.json", manifest);
  } catch (const std::exception& e) {
    warn(e.what());
  }
  release_running_lock();
  result_.outcome = outcome_.value_or(Outcome::kError);
  result_.reason = reason_;
  result_.simulated = opt_.sim;
  result_.simulated_seconds = simulated_s_;
  result_.wall_seconds = wall_s;
  result_.live_wall_seconds = live_wall_s_;
  emit([&](RunObserver& o) { o.on_finished(result_, manifest, results_); });
}

// ---------------------------------------------------------------- the public face

nlohmann::json run_results(const std::vector<UnitResult>& units, const nlohmann::json& manifest) {
  Outcome verdict = Outcome::kPass;
  std::string reason;
  nlohmann::json list = nlohmann::json::array();
  for (const auto& u : units) {
    list.push_back(
        {{"serial", u.serial}, {"verdict", core::name(u.verdict)}, {"reason", u.reason}});
    verdict = core::worse(verdict, u.verdict);
    if (u.verdict != Outcome::kPass)
      reason += (reason.empty() ? "" : "; ") + u.serial + " " + core::to_string(u.verdict) + ": " +
                u.reason;
  }
  if (units.empty()) verdict = Outcome::kError, reason = "no unit";
  if (reason.empty())
    reason = units.size() == 1 ? units[0].reason
                               : "all " + std::to_string(units.size()) + " units within limits";
  nlohmann::json r = {{"verdict", core::name(verdict)},
                      {"reason", reason},
                      {"units", list},
                      {"measurements", nlohmann::json::array()}};
  for (const char* k :
       {"schema_version", "station", "operator", "code_version", "seed", "profile", "mode"})
    if (manifest.contains(k)) r[k] = manifest[k];
  return r;
}

RunResult run_profile(const RunOptions& opt) {
  Run run(opt);
  return run.execute();
}

void StopHandle::request(const std::string& reason) {
  std::lock_guard<std::mutex> g(m_);
  if (!requested_.load() && signal_reason_.load() == nullptr) reason_ = reason;
  requested_ = true;
}

void StopHandle::request_from_signal(const char* reason) noexcept {
  const char* none = nullptr;
  signal_reason_.compare_exchange_strong(none, reason);
  requested_ = true;
}

std::string StopHandle::reason() const {
  if (!requested_.load()) return "";
  std::lock_guard<std::mutex> g(m_);
  if (!reason_.empty()) return reason_;
  if (const char* s = signal_reason_.load()) return s;
  return "aborted by the operator";
}

const char* stop_signal_reason(int sig) noexcept {
  switch (sig) {
    case SIGINT:
      return "interrupted (SIGINT, Ctrl-C)";
    case SIGHUP:
      return "hang-up (SIGHUP: the terminal or session closed)";
    case SIGQUIT:
      return "quit (SIGQUIT)";
    default:
      return "terminated (SIGTERM)";
  }
}

}  // namespace hilbench::bench
