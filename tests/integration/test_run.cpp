// End to end in simulated mode: the real run engine against simulated devices on their real wires.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>

#include <png.h>

#include <cstdlib>
#include <set>
#include <thread>

#include "hilbench/analysis/field.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/progress.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/report.hpp"
#include "hilbench/bench/report_page.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/bench/station_file.hpp"
#include "hilbench/station/server.hpp"
#include "support/cpu_burners.hpp"

#include <httplib.h>

using namespace hilbench;
namespace fs = std::filesystem;

namespace {
std::string slurp(const fs::path& p);

bench::RunOptions short_run(const std::string& name) {
  bench::RunOptions o;
  o.profile_path = app::fixtures_dir() + "/profiles/short.yaml";
  o.out_dir = ::testing::TempDir() + "/hilbench_it_" + name + "_" + std::to_string(::getpid());
  fs::remove_all(o.out_dir);
  o.sim = true;
  o.seed = 5;
  o.unit = "SN-42";
  o.station = "ci";
  o.db_path = ::testing::TempDir() + "/hilbench_it_" + std::to_string(::getpid()) + ".db";
  return o;
}
nlohmann::json load(const fs::path& p) {
  return nlohmann::json::parse(std::ifstream(p));
}
}  // namespace

TEST(EndToEnd, ShortProfilePassesAndLeavesEveryFile) {
  const auto o = short_run("pass");
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const fs::path d(r.run_dir);
  for (const char* f : {"manifest.json", "mag.csv", "gnss.csv", "truth.csv", "table.csv",
                        "calibration.json", "results.json", "filtered.csv", "raw/hmr2300r.bin",
                        "raw/hmr2300r.idx.csv", "raw/bn250.bin"})
    EXPECT_TRUE(fs::exists(d / f)) << f;
  const auto man = load(d / "manifest.json");
  EXPECT_EQ(man["outcome"], "PASS");
  EXPECT_EQ(man["unit"], "SN-42");
  EXPECT_GT(man["simulated_seconds"].get<double>(), 10.0);
  EXPECT_EQ(man["counts"]["mag_samples"], man["counts"]["mag_samples_sent"]);  // nothing lost
  // Lockstep: as fast as the host allows. How fast is measured (tests/bench/bench_run.cpp), not
  // asserted: under the sanitizers beside a build this run went at 9.9x, and a test must not fail
  // on a busy host.
  EXPECT_GT(r.wall_seconds, 0.0);
  EXPECT_EQ(man["clock"]["kind"], "lockstep");
  const auto res = load(d / "results.json");
  EXPECT_EQ(res["verdict"], "PASS");
  const auto cal = load(d / "calibration.json");
  EXPECT_EQ(cal["method"], "truth");
  // fixtures/sim/default.yaml's hard iron and misalignment, recovered through the whole chain.
  EXPECT_NEAR(cal["offset"][0].get<double>(), 0.12, 0.003);
  EXPECT_NEAR(cal["offset"][1].get<double>(), -0.08, 0.003);
  EXPECT_NEAR(cal["misalignment_deg"]["yaw"].get<double>(), 1.2, 0.15);
  // The production record: a database row with every measurement, and junit.xml.
  ASSERT_GT(r.db_row, 0);
  const auto hist = bench::run_history(o.db_path, "SN-42");
  ASSERT_FALSE(hist.empty());
  EXPECT_EQ(hist.front().id, r.db_row);
  EXPECT_EQ(hist.front().outcome, "PASS");
  EXPECT_EQ(hist.front().station, "ci");
  EXPECT_EQ(hist.front().measurements, static_cast<int>(res["measurements"].size()));
  EXPECT_EQ(hist.front().failed, 0);
  std::ifstream junit(d / "junit.xml");
  const std::string jx((std::istreambuf_iterator<char>(junit)), std::istreambuf_iterator<char>());
  EXPECT_NE(jx.find("<testsuite name=\"hilbench.short\""), std::string::npos);
  EXPECT_NE(jx.find("failures=\"0\""), std::string::npos);
  EXPECT_NE(jx.find("<property name=\"unit\" value=\"SN-42\"/>"), std::string::npos);
  EXPECT_NE(jx.find("<property name=\"verdict\" value=\"PASS\"/>"), std::string::npos);
  EXPECT_NE(jx.find("<property name=\"profile_sha256\" value=\"" +
                    man["profile"]["sha256"].get<std::string>() + "\"/>"),
            std::string::npos);
  // A test case for the run, for each limit-checked measurement and for each calibration gate,
  // each with its time; a measurement without a limit is a property, not a test.
  size_t testcases = 0, timed = 0, checked = 0, unchecked = 0;
  for (size_t at = jx.find("<testcase "); at != std::string::npos;
       at = jx.find("<testcase ", at + 1)) {
    ++testcases;
    const std::string tag = jx.substr(at, jx.find('>', at) - at);
    timed += tag.find(" time=\"") != std::string::npos;
  }
  for (const auto& m : res["measurements"]) {
    if (m["outcome"] == "UNCHECKED") {
      ++unchecked;
      EXPECT_NE(jx.find("<property name=\"measurement." + m["name"].get<std::string>() + "\""),
                std::string::npos)
          << m["name"];
    } else {
      ++checked;
    }
  }
  EXPECT_EQ(testcases, 1 + checked + res["calibration"]["gates"].size());
  EXPECT_EQ(timed, testcases);
  EXPECT_GT(unchecked, 0u);
  EXPECT_NE(jx.find("skipped=\"0\""), std::string::npos);
  char suite_time[64];
  std::snprintf(suite_time, sizeof suite_time, "time=\"%.3f\"",
                man["simulated_seconds"].get<double>());
  EXPECT_NE(jx.find(suite_time), std::string::npos) << suite_time;
  {  // The report's page (its plots apart): the same numbers, readable.
    bench::write_report_page(d, man, res, {"table.png"}, "");
    std::ifstream rep(d / "report.html");
    const std::string html((std::istreambuf_iterator<char>(rep)), std::istreambuf_iterator<char>());
    EXPECT_NE(html.find("<td>unit</td><td>SN-42</td>"), std::string::npos) << "strings unquoted";
    EXPECT_NE(html.find("<th>margin</th>"), std::string::npos);
    EXPECT_NE(html.find("<td>cal_residual_rms_pct</td>"), std::string::npos);
    EXPECT_NE(html.find("\u2264 2 %"), std::string::npos) << "limits as written";
    EXPECT_NE(html.find("RMS residual of the best calibration fit"), std::string::npos);
    EXPECT_NE(html.find("matrix (calibrated"), std::string::npos);
    EXPECT_NE(html.find("the profile's sine from the step's start (steps.csv).</figcaption>"),
              std::string::npos);
    // The step timeline from steps.csv: each step with its profile line and bench times.
    EXPECT_NE(html.find("<h2>Step timeline</h2>"), std::string::npos);
    EXPECT_NE(html.find("sphere point 1/16</td><td>short.yaml:9</td><td>"), std::string::npos);
  }
  // Re-analysis from the raw captures alone reproduces the live run's numbers exactly.
  const auto re = bench::reanalyze(r.run_dir, (d / "reanalysis").string());
  // ... and its results.json in the run's own form (one layout for the run and re-analysis).
  EXPECT_EQ(re["verdict"], res["verdict"]);
  EXPECT_EQ(re["units"], res["units"]);
  EXPECT_EQ(load(d / "reanalysis/results.json"), re);
  ASSERT_EQ(re["measurements"].size(), res["measurements"].size());
  for (size_t i = 0; i < res["measurements"].size(); ++i)
    EXPECT_EQ(re["measurements"][i]["value"], res["measurements"][i]["value"])
        << res["measurements"][i]["name"];
  EXPECT_THROW(bench::reanalyze(r.run_dir, (d / "reanalysis").string()),
               std::runtime_error);  // never overwritten
  // mag.csv and truth.csv: a truth row for each magnetometer sample the table's polls span (the
  // first sample comes before the first poll), none with an empty angle; joined on t_s.
  const auto mag = app::read_csv((d / "mag.csv").string());
  const auto truth = app::read_csv((d / "truth.csv").string());
  EXPECT_LE(mag.rows.size() - truth.rows.size(), 3u);
  const auto tm = mag.values("t_s");
  const std::set<double> mag_times(tm.begin(), tm.end());
  for (const auto& row : truth.rows) {
    EXPECT_TRUE(mag_times.count(row[0])) << row[0];
    for (double v : row) EXPECT_TRUE(std::isfinite(v));
  }
  EXPECT_EQ(mag.columns[0], "t_s");
  EXPECT_EQ(mag.columns[1], "x_gauss");
  // Raw bytes kept: a multiple of the 7-byte binary frame after the configuration replies.
  const auto raw_bytes = fs::file_size(d / "raw/hmr2300r.bin");
  EXPECT_EQ((raw_bytes - man["raw"]["hmr2300r"]["stream_start_offset"].get<uint64_t>()) % 7, 0u);
  EXPECT_GE(raw_bytes / 7, mag.rows.size());
}

// The report's plots (written by the plots module with libpng, several processes drawing):
// every one a whole 1200x900 picture with something drawn, and the right way up (the 3D
// cloud's caption at the top, nothing in its bottom rows).
TEST(Report, EveryPlotIsAWholePictureTheRightWayUp) {
  const char* display = std::getenv("DISPLAY");
  if (!display || !*display) GTEST_SKIP() << "no X display (./hilbench test runs under xvfb-run)";
  const auto o = short_run("plots");
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const auto pngs = bench::write_report(r.run_dir);
  ASSERT_EQ(pngs.size(), 17u);
  for (const auto& name : pngs) {
    const std::string file = r.run_dir + "/" + name;
    png_image img{};
    img.version = PNG_IMAGE_VERSION;
    ASSERT_TRUE(png_image_begin_read_from_file(&img, file.c_str())) << file << ": " << img.message;
    img.format = PNG_FORMAT_RGB;
    std::vector<unsigned char> px(PNG_IMAGE_SIZE(img));
    ASSERT_TRUE(png_image_finish_read(&img, nullptr, px.data(), 0, nullptr)) << img.message;
    ASSERT_EQ(img.width, 1200u) << name;
    ASSERT_EQ(img.height, 900u) << name;
    auto dark_in_rows = [&](size_t first, size_t last) {
      size_t n = 0;
      for (size_t i = first * 1200 * 3; i < last * 1200 * 3; i += 3)
        n += px[i] < 128 && px[i + 1] < 128 && px[i + 2] < 128;
      return n;
    };
    size_t drawn = 0;
    for (size_t i = 0; i < px.size(); i += 3)
      drawn += px[i] != 255 || px[i + 1] != 255 || px[i + 2] != 255;
    EXPECT_GT(drawn, px.size() / 3 / 100) << name << ": less than 1 % of it drawn";
    EXPECT_GT(dark_in_rows(0, 60), 200u) << name << ": no title in its top rows";
    if (name == "cloud_3d.png") {
      EXPECT_EQ(dark_in_rows(860, 900), 0u) << "upside down";
    }
    EXPECT_LT(fs::file_size(file), 600'000u) << name;
  }
  fs::remove_all(r.run_dir);
}

TEST(EndToEnd, InterruptedRunIsAbortedWithTheTableStoppedAndLogsKept) {
  auto o = short_run("abort");
  // Ctrl-C 5 s into the run (what the signal handler asks of the run's stop).
  o.stop = std::make_shared<bench::StopHandle>();
  o.sim_events.push_back({5.0, [stop = o.stop](bench::SimWorld&) {
                            stop->request_from_signal("interrupted (test)");
                          }});
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  // Seen within the engine's 0.25 s of simulated time.
  EXPECT_GE(r.simulated_seconds, 5.0);
  EXPECT_LE(r.simulated_seconds, 5.3);
  EXPECT_EQ(r.reason, "interrupted (test)");
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  EXPECT_EQ(man["outcome"], "ABORTED");
  EXPECT_GT(man["counts"]["mag_samples"].get<int>(), 100);
  EXPECT_GT(fs::file_size(fs::path(r.run_dir) / "raw/hmr2300r.bin"), 700u);
  EXPECT_EQ(load(fs::path(r.run_dir) / "results.json")["verdict"], "ABORTED");
}

TEST(EndToEnd, AStopAskedBeforeTheRunBeginsIsKept) {
  // Issue 32: the engine cleared a process-wide stop flag as it prepared, so a Stop pressed just
  // after Start was lost (the station asked again at "connect" to get round it).
  auto o = short_run("early_stop");
  o.stop = std::make_shared<bench::StopHandle>();
  o.stop->request("stopped before it began (test)");
  o.stop->request("a second reason, not recorded");
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_EQ(r.reason, "stopped before it began (test)");
  EXPECT_EQ(load(fs::path(r.run_dir) / "manifest.json")["counts"]["table_polls"], 0);
  EXPECT_EQ(load(fs::path(r.run_dir) / "results.json")["verdict"], "ABORTED");
}

// The engine prints nothing itself: what reaches the terminal is an observer's (the command line
// adds a TerminalProgress; the station view one for warnings alone).
TEST(EndToEnd, TheEngineSaysNothingItselfItsTerminalObserverDoes) {
  const std::string no_db = "/proc/hilbench-no-such-folder/runs.db";  // a warning: not recorded
  auto run_capturing_stderr = [&](const std::string& name, bench::RunObserver* terminal) {
    auto o = short_run(name);
    o.db_path = no_db;
    if (terminal) o.observers = {terminal};
    ::testing::internal::CaptureStderr();
    const auto r = bench::run_profile(o);
    const std::string err = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
    return err;
  };
  EXPECT_EQ(run_capturing_stderr("silent", nullptr), "");
  bench::TerminalProgress quiet(true, false);
  const std::string warnings = run_capturing_stderr("quiet", &quiet);
  EXPECT_NE(warnings.find("hilbench: warning: "), std::string::npos) << warnings;
  EXPECT_EQ(warnings.find("step 1/34"), std::string::npos) << warnings;
  bench::TerminalProgress told(false, false);
  const std::string progress = run_capturing_stderr("told", &told);
  EXPECT_NE(progress.find("step 1/34 sphere point 1/16"), std::string::npos) << progress;
  EXPECT_NE(progress.find("hilbench: warning: "), std::string::npos) << progress;
}

TEST(EndToEnd, TwoRunsInOneProcessStopApart) {
  // Each run has its own stop: stopping one (as a station stops its own run, or a stalled clock
  // its own) leaves the other to finish and pass.
  auto a = short_run("apart_a"), b = short_run("apart_b");
  a.db_path = b.db_path = "";
  a.stop = std::make_shared<bench::StopHandle>();
  a.sim_events.push_back({3.0, [stop = a.stop](bench::SimWorld&) { stop->request("stop a"); }});
  bench::RunResult ra, rb;
  std::thread ta([&] { ra = bench::run_profile(a); });
  std::thread tb([&] { rb = bench::run_profile(b); });
  ta.join();
  tb.join();
  EXPECT_EQ(ra.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_EQ(ra.reason, "stop a");
  EXPECT_LE(ra.simulated_seconds, 3.3);
  EXPECT_EQ(rb.outcome, hilbench::core::Outcome::kPass) << rb.reason;
  EXPECT_GT(rb.simulated_seconds, 30.0);
}

TEST(EndToEnd, ExistingRunFolderIsNeverOverwritten) {
  auto o = short_run("exists");
  fs::create_directories(o.out_dir);
  std::ofstream(o.out_dir + "/keep.txt") << "x";
  EXPECT_THROW(bench::run_profile(o), bench::ProfileError);
  EXPECT_TRUE(fs::exists(o.out_dir + "/keep.txt"));
}

TEST(EndToEnd, ControllerFallingSilentAbortsTheRunAndKeepsTheLogs) {
  auto o = short_run("silent");
  o.sim_events.push_back({5.0, [](bench::SimWorld& w) { w.server().faults().silent = true; }});
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_NE(r.reason.find("turntable link lost"), std::string::npos) << r.reason;
  EXPECT_NE(r.reason.find("no reply from modbus-tcp://127.0.0.1:"), std::string::npos) << r.reason;
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  EXPECT_EQ(man["outcome"], "ABORTED");
  EXPECT_GT(man["counts"]["mag_samples"].get<int>(), 100);
  EXPECT_GT(man["counts"]["table_polls"].get<int>(), 10);
  EXPECT_EQ(load(fs::path(r.run_dir) / "results.json")["verdict"], "ABORTED");
  // The database row is written for an aborted run too, with its reason; junit.xml reports the
  // error.
  const auto hist = bench::run_history(o.db_path, "SN-42");
  ASSERT_FALSE(hist.empty());
  EXPECT_EQ(hist.front().id, r.db_row);
  EXPECT_EQ(hist.front().outcome, "ABORTED");
  EXPECT_NE(hist.front().reason.find("turntable link lost"), std::string::npos);
  std::ifstream junit(fs::path(r.run_dir) / "junit.xml");
  const std::string jx((std::istreambuf_iterator<char>(junit)), std::istreambuf_iterator<char>());
  EXPECT_NE(jx.find("errors=\"1\""), std::string::npos) << jx;
  // run.log says how it ended, and from when the link went quiet (simulated t >= 5 s).
  const std::string log = slurp(fs::path(r.run_dir) / "run.log");
  EXPECT_NE(log.find("warning t="), std::string::npos) << log.substr(log.size() - 600);
  EXPECT_NE(log.find("run ABORTED: turntable link lost"), std::string::npos)
      << log.substr(log.size() - 600);
}

// Every run folder holds run.log (issue 34): the terminal's lines and the detail it shows only
// with --verbose, each line "UTC level t=RUN_CLOCK s text"; one line per step, per measurement,
// the limits read from the controller, the unit identified, the record, the outcome last.
TEST(EndToEnd, TheRunLogKeepsEveryLineWithItsUtcAndRunTime) {
  const auto o = short_run("runlog");
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  std::ifstream in(fs::path(r.run_dir) / "run.log");
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_GT(lines.size(), 20u);
  static const std::regex form(
      R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z (debug|info|warning|error) +t= *-?\d+\.\d{3} s .+)");
  size_t steps = 0, measurements = 0, gates = 0, limits = 0, identified = 0, record = 0;
  double last_t = -1;
  for (const auto& l : lines) {
    EXPECT_TRUE(std::regex_match(l, form)) << l;
    steps += l.find(" s step ") != std::string::npos;
    const bool m = l.find(" s measurement of ") != std::string::npos;
    const bool gate = m && l.find("\"gate\":true") != std::string::npos;
    measurements += m && !gate;
    gates += gate;
    limits += l.find("table limits read from the controller") != std::string::npos;
    identified += l.find("unit identified: ") != std::string::npos;
    record += l.find("record: 1 row(s) in ") != std::string::npos;
    const double t = std::stod(l.substr(l.find("t=") + 2));
    EXPECT_GE(t, last_t) << l;  // the run's clock never goes back
    last_t = t;
  }
  const auto prof = bench::load_profile(o.profile_path);
  const auto res = load(fs::path(r.run_dir) / "results.json");
  EXPECT_EQ(steps, prof.steps.size());
  EXPECT_EQ(measurements, res["measurements"].size());
  EXPECT_EQ(gates, res["calibration"]["gates"].size());  // each calibration gate, logged as one
  EXPECT_EQ(limits, 3u);
  EXPECT_EQ(identified, 1u);
  EXPECT_EQ(record, 1u);
  EXPECT_NE(lines.back().find("run PASS"), std::string::npos) << lines.back();
}

TEST(EndToEnd, StuckAxisAbortsWithTheAxisAndTheFault) {
  auto o = short_run("stuck");
  o.on_sim_started = [](bench::SimWorld& w) { w.server().faults().stuck_axis = 1; };
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_NE(r.reason.find("pitch axis fault: following error"), std::string::npos) << r.reason;
}

namespace {
// Simulated devices outside the run: the run sees them only through --turntable/--hmr2300r/--bn250,
// as it would see real hardware.
struct ExternalDevices {
  core::WallClock clock{1.0};  // not in lockstep with the run: like hardware, its own time
  analysis::ReferenceField field{app::magnetic_dir()};
  bench::SimWorld world{bench::load_sim_config(app::fixtures_dir() + "/sim/default.yaml"), clock,
                        field, 3};
  ExternalDevices() { world.start(); }
  bench::RunOptions options(const std::string& name) {
    auto o = short_run(name);
    o.sim = false;
    o.turntable_uri = world.turntable_uri();
    o.magnetometer_devs = {world.magnetometer_path()};
    o.gnss_dev = world.gnss_path();
    o.table_config = app::fixtures_dir() + "/sim/default.yaml";  // the simulated table's own limits
    return o;
  }
};
std::string write_file(const std::string& name, const std::string& text) {
  const std::string p = ::testing::TempDir() + "/" + std::to_string(::getpid()) + "_" + name;
  std::ofstream(p) << text;
  return p;
}
// A run refused as a usage mistake (issue 15, point 6): its reason, and nothing left behind: no
// run folder, no database row.
std::string refused_before_anything(const bench::RunOptions& o) {
  try {
    bench::run_profile(o);
    ADD_FAILURE() << "the run was not refused";
  } catch (const bench::ProfileError& e) {
    EXPECT_FALSE(fs::exists(o.out_dir)) << o.out_dir;
    if (!o.db_path.empty() && fs::exists(o.db_path)) {
      for (const auto& row : bench::run_history(o.db_path, ""))
        EXPECT_NE(fs::path(row.run_dir).filename(), fs::path(o.out_dir).filename())
            << "a database row for a refused run";
    }
    return e.what();
  }
  return "";
}
// What a loader says of a file holding `yaml`, after the file's name ("no error" if it takes it).
template <typename Load>
std::string error_of_loading(Load load, const std::string& yaml) {
  const std::string p = write_file("loaded.yaml", yaml);
  try {
    load(p);
  } catch (const bench::ProfileError& e) {
    return std::string(e.what()).substr(p.size());
  }
  return "no error";
}
}  // namespace

TEST(HardwareMode, NothingMovesWithoutConfirmation) {
  ExternalDevices dev;
  auto o = dev.options("hw_noconfirm");
  bool asked = false;
  o.confirm_motion = [&](const bench::Profile& p, const std::string& uri) {
    asked = true;
    EXPECT_EQ(p.name, "short");
    EXPECT_EQ(uri, dev.world.turntable_uri());
    return false;
  };
  const auto r = bench::run_profile(o);
  EXPECT_TRUE(asked);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_EQ(r.reason, "motion not confirmed by the operator: nothing moved");
  const auto att = dev.world.server().requests();
  EXPECT_GT(att, 0u);  // it talked to the controller (identity, limits) ...
  const auto table = app::read_csv((fs::path(r.run_dir) / "table.csv").string());
  EXPECT_TRUE(table.rows.empty());  // ... but never started polling, homing or moving
}

// The station view on hardware: motion waits for the controlling page's answer; "no" moves nothing.
// Only the page holding control may start or answer (the browser test drives the page itself).
TEST(HardwareMode, TheStationViewAsksTheControllingPageBeforeAnythingMoves) {
  ExternalDevices dev;
  station::ServerOptions so;
  so.port = 0;
  so.web_dir = app::web_dir();
  so.runs_dir = ::testing::TempDir() + "/hilbench_sv_" + std::to_string(::getpid());
  fs::remove_all(so.runs_dir);
  fs::create_directories(so.runs_dir);
  so.token = "t0ken";
  so.profiles = station::profiles_in(app::fixtures_dir() + "/profiles");
  so.base = dev.options("sv_hw");
  so.new_run_dir = [dir = so.runs_dir] { return dir + "/run1"; };
  station::Server server(so);
  const int port = server.bind();
  std::thread serving([&] { server.serve(); });
  httplib::Client c("127.0.0.1", port);
  const httplib::Headers token{{"X-Hilbench-Token", "t0ken"}};
  auto claim = c.Post("/api/control", token, "", "application/json");
  ASSERT_TRUE(claim);
  ASSERT_EQ(claim->status, 200) << claim->body;
  const std::string control = nlohmann::json::parse(claim->body)["control"];
  EXPECT_EQ(c.Post("/api/control", token, "", "application/json")->status, 409);  // held
  const std::string start = R"({"unit": "HW-1", "profile": "short"})";
  EXPECT_EQ(c.Post("/api/start", start, "application/json")->status, 403);         // no token
  EXPECT_EQ(c.Post("/api/start", token, start, "application/json")->status, 409);  // not in control
  httplib::Headers both = token;
  both.emplace("X-Hilbench-Control", control);
  EXPECT_EQ(
      c.Post("/api/start", both, R"({"unit": "", "profile": "short"})", "application/json")->status,
      400);
  EXPECT_EQ(c.Post("/api/start", both, R"({"unit": "HW-1", "profile": "../x"})", "application/json")
                ->status,
            400);
  for (const char* body : {"[1]", R"({"unit": 5, "profile": "short"})", R"({"unit": "HW-1"})", "{"})
    EXPECT_EQ(c.Post("/api/start", both, body, "application/json")->status, 400) << body;
  ASSERT_EQ(c.Post("/api/start", both, start, "application/json")->status, 202);
  // The engine has connected and checked the limits; it waits for the page's answer.
  nlohmann::json question;
  for (int i = 0; i < 600 && question.is_null(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    question = nlohmann::json::parse(server.hub().snapshot().data)["question"];
  }
  ASSERT_TRUE(question.is_string()) << "no confirmation asked";
  EXPECT_NE(question.get<std::string>().find(dev.world.turntable_uri()), std::string::npos);
  EXPECT_NE(question.get<std::string>().find("'short'"), std::string::npos);
  EXPECT_EQ(nlohmann::json::parse(c.Get("/api/status")->body)["state"], "running");
  ASSERT_EQ(c.Post("/api/confirm", both, R"({"yes": false})", "application/json")->status, 200);
  nlohmann::json status;
  for (int i = 0; i < 600 && status["state"] != "done"; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    status = nlohmann::json::parse(c.Get("/api/status")->body);
  }
  EXPECT_EQ(status["verdict"], "ABORTED");
  EXPECT_EQ(status["reason"], "motion not confirmed by the operator: nothing moved");
  EXPECT_EQ(status["unit"], "HW-1");
  const auto table = app::read_csv(so.runs_dir + "/run1/table.csv");
  EXPECT_TRUE(table.rows.empty());  // never homed or moved
  // A run folder's files are served; nothing outside them is.
  EXPECT_EQ(c.Get("/runs/run1/manifest.json")->status, 200);
  EXPECT_EQ(c.Get("/runs/run1/../../etc/passwd")->status, 404);
  EXPECT_EQ(c.Get("/runs/hilbench_it.db")->status, 404);
  // Climbing to / however it is spelled, a symlink and a hard link out of a run folder: refused
  // (issue 36: the test's traversal never climbed far enough to tell the checks apart).
  std::string climb = "/runs/run1";
  for (int i = 0; i < 24; ++i) climb += "/..";
  EXPECT_EQ(c.Get(climb + "/etc/passwd")->status, 404);
  std::string encoded = "/runs/run1";
  for (int i = 0; i < 24; ++i) encoded += "/%2e%2e";
  EXPECT_EQ(c.Get(encoded + "/etc/passwd")->status, 404);
  EXPECT_EQ(c.Get("/runs/run1/%2e%2e%2f%2e%2e%2fetc%2fpasswd")->status, 404);
  fs::create_symlink("/etc/passwd", so.runs_dir + "/run1/passwd_link");
  EXPECT_EQ(c.Get("/runs/run1/passwd_link")->status, 404);
  const std::string outside =
      ::testing::TempDir() + "/hilbench_sv_secret_" + std::to_string(::getpid());
  std::ofstream(outside) << "secret\n";
  std::error_code link_ec;
  fs::create_hard_link(outside, so.runs_dir + "/run1/hard_link", link_ec);
  if (!link_ec) {
    EXPECT_EQ(c.Get("/runs/run1/hard_link")->status, 404);
  }
  fs::remove(outside);
  server.stop();
  serving.join();
}

// What every viewer of the station view reads: numbered events, a snapshot for a page that has just
// come or fell behind, live events only when something arrived.
TEST(StationView, EventsAreNumberedAndAViewerThatFellBehindStartsAgainFromASnapshot) {
  station::Hub hub("s-1", "simulated");
  hub.begin_run("U-1", "short", "run-a");
  const uint64_t at_start = hub.snapshot().seq;
  hub.on_mag("2300R-1", {{0.5, {0.1, 0.2, 0.3}}, {0.51, {0.1, 0.2, 0.31}}});
  hub.on_table(0.52, {1, 2, 3});
  hub.flush_live();
  hub.flush_live();  // nothing new: no event
  auto got = hub.events_after(at_start, std::chrono::milliseconds(0));
  ASSERT_TRUE(got);
  ASSERT_EQ(got->size(), 1u);
  EXPECT_EQ((*got)[0].type, "live");
  const auto live = nlohmann::json::parse((*got)[0].data);
  EXPECT_EQ(live["sensors"]["2300R-1"]["points"].size(), 2u);
  EXPECT_EQ(live["sensors"]["2300R-1"]["points"][1][3], 0.31);
  EXPECT_EQ(live["table"]["deg"][2], 3.0);
  EXPECT_GE(live["rx_last_wall_ms"].get<double>(), live["rx_first_wall_ms"].get<double>());
  // Waiting with nothing new gives nothing, not an error.
  EXPECT_TRUE(hub.events_after(hub.snapshot().seq, std::chrono::milliseconds(10))->empty());
  for (int i = 0; i < 5000; ++i) hub.note("line " + std::to_string(i));
  EXPECT_FALSE(hub.events_after(at_start, std::chrono::milliseconds(0)));  // a new snapshot
  const uint64_t now = hub.snapshot().seq;
  EXPECT_EQ(hub.events_after(now - 5, std::chrono::milliseconds(0))->size(), 5u);
  const auto snap = nlohmann::json::parse(hub.snapshot().data);
  EXPECT_EQ(snap["status"]["state"], "running");
  EXPECT_TRUE(snap["status"]["verdict"].is_null());
  EXPECT_EQ(snap["sensors"]["2300R-1"]["samples"], 2);
  hub.end_run(hilbench::core::Outcome::kFail, "mag_mae_filtered_pct = 3 %",
              "/runs/run-a/report.html");
  EXPECT_EQ(hub.status()["verdict"], "FAIL");
  EXPECT_EQ(hub.status()["unit"], "U-1");
}

TEST(HardwareMode, TableConfigTighterThanTheProfileRefusesBeforeConnecting) {
  ExternalDevices dev;
  auto o = dev.options("hw_tight");
  o.table_config =
      write_file("tight_table.yaml",
                 "turntable:\n"
                 "  roll:  {continuous: true, max_rate_dps: 300, max_accel_dps2: 600}\n"
                 "  pitch: {min_deg: -45, max_deg: 45, max_rate_dps: 200, max_accel_dps2: 400}\n"
                 "  yaw:   {continuous: true, max_rate_dps: 200, max_accel_dps2: 400}\n");
  o.confirm_motion = [](const bench::Profile&, const std::string&) { return true; };
  const std::string why = refused_before_anything(o);
  EXPECT_NE(why.find("short.yaml:9: step 1 (sphere point 1/16): pitch: target"), std::string::npos)
      << why;
  EXPECT_NE(why.find("outside the window [-45.000, 45.000] deg"), std::string::npos) << why;
  EXPECT_EQ(dev.world.server().requests(), 0u);  // refused before the controller heard anything
}

TEST(HardwareMode, NeedsATableConfig) {
  ExternalDevices dev;
  auto o = dev.options("hw_noconfig");
  o.table_config.clear();
  const std::string why = refused_before_anything(o);
  EXPECT_NE(why.find("needs --table-config"), std::string::npos) << why;
}

TEST(EndToEnd, SecondPassVerifiesACalibrationAgainstTruth) {
  const auto first = bench::run_profile(short_run("cal_first"));
  ASSERT_EQ(first.outcome, hilbench::core::Outcome::kPass) << first.reason;
  auto o = short_run("cal_verify");
  o.seed = 6;
  o.verify_with = first.run_dir + "/calibration.json";
  const auto second = bench::run_profile(o);
  ASSERT_EQ(second.outcome, hilbench::core::Outcome::kPass) << second.reason;
  const auto res = load(fs::path(second.run_dir) / "results.json");
  auto value = [&](const nlohmann::json& r, const std::string& name) {
    for (const auto& m : r["measurements"])
      if (m["name"] == name) return m["value"].get<double>();
    ADD_FAILURE() << "no measurement " << name;
    return 0.0;
  };
  // The first run's calibration holds on the second run's data: its residual is this run's own
  // floor.
  EXPECT_NEAR(value(res, "verify_residual_rms_pct"), value(res, "cal_residual_rms_pct"), 0.15);
  // A wrong calibration shows: 20 mG more hard iron on x (3.7 % of the field).
  auto bad = load(fs::path(first.run_dir) / "calibration.json");
  bad["offset"][0] = bad["offset"][0].get<double>() + 0.020;
  const std::string bad_path = first.run_dir + "/bad_calibration.json";
  std::ofstream(bad_path) << bad.dump();
  auto o3 = short_run("cal_verify_bad");
  o3.verify_with = bad_path;
  const auto third = bench::run_profile(o3);
  const auto res3 = load(fs::path(third.run_dir) / "results.json");
  EXPECT_GT(value(res3, "verify_residual_rms_pct"), 2 * value(res3, "cal_residual_rms_pct"));
}

namespace {
// Re-analysis from a several-unit run's raw captures gives every unit's numbers again.
nlohmann::json expect_reanalysis_equal(const bench::RunResult& r) {
  const fs::path d(r.run_dir);
  const auto re = bench::reanalyze(r.run_dir, (d / "reanalysis").string());
  for (const auto& u : r.units) {
    const auto live = load(d / "units" / u.serial / "results.json");
    const auto again = load(d / "reanalysis/units" / u.serial / "results.json");
    EXPECT_EQ(live["measurements"].size(), again["measurements"].size()) << u.serial;
    for (size_t i = 0; i < live["measurements"].size() && i < again["measurements"].size(); ++i)
      EXPECT_EQ(live["measurements"][i]["value"], again["measurements"][i]["value"])
          << u.serial << " " << live["measurements"][i]["name"];
  }
  return re;
}
std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
const char* kRunFiles[] = {
    "mag.csv",       "gnss.csv",         "table.csv",        "truth.csv",
    "filtered.csv",  "calibration.json", "raw/hmr2300r.bin", "raw/hmr2300r.idx.csv",
    "raw/bn250.bin", "raw/bn250.idx.csv"};
}  // namespace

// Lockstep virtual time (issue 12): the same seed gives the same run, byte for byte, however
// loaded the host is; another seed gives other samples.
TEST(Lockstep, SameSeedSameFilesBesideTwoBusyProcesses) {
  std::vector<bench::RunResult> runs;
  for (const auto& [name, seed] : {std::pair{"det_a", 5}, {"det_b", 5}, {"det_c", 6}}) {
    auto o = short_run(name);
    o.seed = static_cast<uint64_t>(seed);
    o.db_path.clear();
    hilbench::testing::CpuBurners burn(2, 120);
    runs.push_back(bench::run_profile(o));
    ASSERT_EQ(runs.back().outcome, hilbench::core::Outcome::kPass) << runs.back().reason;
  }
  const fs::path a(runs[0].run_dir), b(runs[1].run_dir), c(runs[2].run_dir);
  for (const char* f : kRunFiles) {
    EXPECT_FALSE(slurp(a / f).empty()) << f;
    EXPECT_TRUE(slurp(a / f) == slurp(b / f)) << f << " differs between two runs of seed 5";
  }
  const auto ra = load(a / "results.json"), rb = load(b / "results.json");
  EXPECT_EQ(ra["verdict"], rb["verdict"]);
  EXPECT_EQ(ra["measurements"], rb["measurements"]);
  const auto ma = load(a / "manifest.json"), mb = load(b / "manifest.json");
  EXPECT_EQ(ma["simulated_seconds"], mb["simulated_seconds"]);
  EXPECT_EQ(ma["counts"], mb["counts"]);
  // Another seed: other noise in every sample, the same table motion.
  EXPECT_NE(slurp(a / "mag.csv"), slurp(c / "mag.csv"));
  EXPECT_NE(slurp(a / "raw/hmr2300r.bin"), slurp(c / "raw/hmr2300r.bin"));
  EXPECT_NE(load(c / "results.json")["measurements"], ra["measurements"]);
}

// run --compress (issue 17): the per-sample CSVs are gzip files whose content is the plain run's,
// byte for byte (the system's gunzip says so), with the same measurements; re-analysing the
// folder keeps it compressed, and its report's plots (read from the .csv.gz) are the plain run's.
TEST(EndToEnd, ACompressedRunFolderHoldsThePlainRunsFilesInGzip) {
  auto plain_o = short_run("plain"), gz_o = short_run("gz");
  plain_o.db_path.clear(), gz_o.db_path.clear();
  gz_o.compress = true;
  const auto plain = bench::run_profile(plain_o), gz = bench::run_profile(gz_o);
  ASSERT_EQ(plain.outcome, hilbench::core::Outcome::kPass) << plain.reason;
  ASSERT_EQ(gz.outcome, hilbench::core::Outcome::kPass) << gz.reason;
  const fs::path p(plain.run_dir), z(gz.run_dir);
  auto same_after_gunzip = [](const fs::path& gz_file, const fs::path& plain_file) {
    return std::system(
               ("gunzip -c '" + gz_file.string() + "' | cmp -s - '" + plain_file.string() + "'")
                   .c_str()) == 0;
  };
  for (const char* f : {"mag.csv", "truth.csv", "table.csv", "filtered.csv"}) {
    EXPECT_FALSE(fs::exists(z / f)) << f << " written uncompressed too";
    ASSERT_TRUE(fs::exists(z / (std::string(f) + ".gz"))) << f;
    EXPECT_LT(fs::file_size(z / (std::string(f) + ".gz")) * 2, fs::file_size(p / f)) << f;
    EXPECT_TRUE(same_after_gunzip(z / (std::string(f) + ".gz"), p / f)) << f;
  }
  EXPECT_EQ(slurp(z / "calibration.json"), slurp(p / "calibration.json"));
  EXPECT_EQ(load(z / "results.json")["measurements"], load(p / "results.json")["measurements"]);
  EXPECT_EQ(load(z / "manifest.json")["csv_compression"], "gzip");
  EXPECT_EQ(load(p / "manifest.json")["csv_compression"], "none");
  // Re-analysis from the raw captures writes a compressed folder too, with the same numbers.
  const auto re = bench::reanalyze(gz.run_dir, (z / "reanalysis").string());
  for (const char* f : {"mag.csv", "truth.csv", "table.csv", "filtered.csv"})
    EXPECT_TRUE(same_after_gunzip(z / "reanalysis" / (std::string(f) + ".gz"), p / f)) << f;
  EXPECT_EQ(re["measurements"], load(p / "results.json")["measurements"]);
  const char* display = std::getenv("DISPLAY");
  if (display && *display) {
    const auto pngs = bench::write_report(gz.run_dir);
    ASSERT_EQ(pngs, bench::write_report(plain.run_dir));
    for (const auto& png : pngs)
      EXPECT_TRUE(slurp(z / png) == slurp(p / png)) << png << " differs from the plain run's";
  }
  fs::remove_all(p), fs::remove_all(z);
}

// A device that stops sending is found by its silence in simulated time: at the same instant in
// every run.
TEST(Lockstep, MagnetometerDyingMidRunAbortsAfterOneSecondOfSilence) {
  auto o = short_run("dead_hmr");
  o.sim_events.push_back({5.0, [](bench::SimWorld& w) { w.magnetometer().inject_dead(true); }});
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  // The simulated unit reports the serial typed for it (short_run's --unit).
  EXPECT_NE(r.reason.find("HMR2300R SN-42 on /dev/pts/"), std::string::npos) << r.reason;
  EXPECT_NE(r.reason.find(" silent for 1 s"), std::string::npos) << r.reason;
  // The last sample came just before 5 s, its silence limit 1 s later.
  EXPECT_GT(r.simulated_seconds, 5.9);
  EXPECT_LT(r.simulated_seconds, 6.1);
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  EXPECT_EQ(man["outcome"], "ABORTED");
  const auto mag = app::read_csv((fs::path(r.run_dir) / "mag.csv").string());
  ASSERT_FALSE(mag.rows.empty());
  // Every sample logged until the device died is kept: the last one left it before 5 s and
  // arrived a frame's line time later (7 bytes at 19200 baud, 3.6 ms).
  EXPECT_LT(mag.rows.back()[0], 5.0 + 7 * 10.0 / 19200);
  EXPECT_GT(mag.rows.size(), 600u);
}

// Timing health (issue 12): a run whose magnetometer and table time bases disagree fails with
// that reason first, not with an unexplained MAE. The run's own files, with the magnetometer's
// times moved as a host that slipped would have stamped them.
TEST(TimingHealth, SlippedTimeBasesFailWithTheirOwnReason) {
  const auto r = bench::run_profile(short_run("timing"));
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const auto profile = bench::load_profile(app::fixtures_dir() + "/profiles/short.yaml");
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  auto analyse_with = [&](const std::string& name, const std::function<void(app::Table&)>& edit) {
    const fs::path d = fs::path(r.run_dir).string() + "_" + name;
    fs::copy(r.run_dir, d, fs::copy_options::recursive);
    app::Table mag = app::read_csv((d / "mag.csv").string());
    edit(mag);
    app::write_csv((d / "mag.csv").string(), mag);
    return bench::analyze_run_dir(d.string(), profile, man);
  };
  auto value = [](const nlohmann::json& res, const std::string& name) {
    for (const auto& m : res["measurements"])
      if (m["name"] == name) return m;
    return nlohmann::json();
  };
  // Samples stamped 40 ms early: they show motion before the table made it.
  const auto early = analyse_with("early", [](app::Table& m) {
    for (auto row : m.rows) row[0] -= 0.040, row[4] -= 0.040;
  });
  EXPECT_EQ(early["verdict"], "FAIL");
  EXPECT_NEAR(value(early, "mag_latency_ms")["value"].get<double>(), -40.0, 7.0);
  EXPECT_EQ(value(early, "mag_latency_ms")["outcome"], "FAIL");
  EXPECT_EQ(early["reason"].get<std::string>().rfind("timing: mag_latency_ms", 0), 0u)
      << early["reason"];
  // Receipt times scattered by a loaded host: +-30 ms around the grid.
  const auto scattered = analyse_with("scattered", [](app::Table& m) {
    for (size_t i = 0; i < m.rows.size(); ++i) m.rows[i][4] += (i % 2 ? 0.03 : -0.03);
  });
  EXPECT_EQ(value(scattered, "mag_rx_jitter_ms")["outcome"], "FAIL");
  EXPECT_NEAR(value(scattered, "mag_rx_jitter_ms")["value"].get<double>(), 30.0, 1.0);
  EXPECT_NE(scattered["reason"].get<std::string>().find("timing: "), std::string::npos);
  // The live run itself: lockstep, no jitter, and late by no more than the serial line makes a
  // sample (a binary frame takes 3.6 ms at 19200 baud).
  const auto live = load(fs::path(r.run_dir) / "results.json");
  EXPECT_EQ(value(live, "mag_rx_jitter_ms")["value"].get<double>(), 0.0);
  EXPECT_GT(value(live, "mag_latency_ms")["value"].get<double>(), 0.0);
  EXPECT_LT(value(live, "mag_latency_ms")["value"].get<double>(), 7 * 10.0 / 19200 * 1000);
}

// Several units on one table (issue 13): each identified by the serial number it reports, each
// with its own folder, calibration, verdict and record; the run's verdict is the worst unit's.
TEST(Units, FourUnitsOneProfileOneDistortedUnitFailsAlone) {
  auto o = short_run("four_units");
  o.profile_path = app::fixtures_dir() + "/profiles/acceptance.yaml";
  o.sim_config = app::fixtures_dir() + "/sim/four_units.yaml";
  o.unit = "unknown";
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.units.size(), 4u);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kFail) << r.reason;
  // Its 1.4 G of hard iron fails the profile's limit and the fit's offset gate (±1 G an axis).
  EXPECT_NE(r.reason.find("2300R-00923 FAIL: calibration gate offset_in_range failed"),
            std::string::npos)
      << r.reason;
  EXPECT_NE(r.reason.find("hard_iron_gauss = 1.39"), std::string::npos) << r.reason;
  const fs::path d(r.run_dir);
  const auto res = load(d / "results.json");
  EXPECT_EQ(res["verdict"], "FAIL");
  ASSERT_EQ(res["units"].size(), 4u);
  for (const auto& u : res["units"]) {
    const std::string serial = u["serial"];
    EXPECT_EQ(u["verdict"], serial == "2300R-00923" ? "FAIL" : "PASS") << serial << u["reason"];
    for (const char* f : {"mag.csv", "truth.csv", "calibration.json", "filtered.csv",
                          "results.json", "raw/hmr2300r.bin", "raw/hmr2300r.idx.csv"})
      EXPECT_TRUE(fs::exists(d / "units" / serial / f)) << serial << "/" << f;
    const auto ur = load(d / "units" / serial / "results.json");
    EXPECT_EQ(ur["verdict"], u["verdict"]);
    EXPECT_GT(ur["measurements"].size(), 10u);
  }
  // Each unit's own hard iron, recovered from its own samples.
  const auto cal = load(d / "units/2300R-00418/calibration.json");
  EXPECT_NEAR(cal["offset"][0].get<double>(), -0.05, 0.005);
  EXPECT_NEAR(cal["offset"][1].get<double>(), 0.10, 0.005);
  // The table and the receiver are the run's, once.
  for (const char* f : {"table.csv", "gnss.csv", "raw/bn250.bin", "manifest.json", "junit.xml"})
    EXPECT_TRUE(fs::exists(d / f)) << f;
  EXPECT_FALSE(fs::exists(d / "mag.csv"));
  // One testsuite and one database row per unit.
  std::ifstream junit(d / "junit.xml");
  const std::string jx((std::istreambuf_iterator<char>(junit)), std::istreambuf_iterator<char>());
  size_t suites = 0;
  for (size_t at = jx.find("<testsuite "); at != std::string::npos;
       at = jx.find("<testsuite ", at + 1))
    ++suites;
  EXPECT_EQ(suites, 4u);
  EXPECT_NE(jx.find("<testsuite name=\"hilbench.acceptance.2300R-00923\""), std::string::npos);
  for (const auto& u : r.units) {
    const auto hist = bench::run_history(o.db_path, u.serial);
    ASSERT_FALSE(hist.empty()) << u.serial;
    EXPECT_EQ(hist.front().outcome, hilbench::core::to_string(u.verdict));
    EXPECT_EQ(hist.front().id, u.db_row);
  }
  EXPECT_EQ(expect_reanalysis_equal(r)["verdict"], "FAIL");
}

TEST(Units, AUnitThatDiesFailsAloneAndTheOthersFinish) {
  auto o = short_run("unit_dies");
  o.sim_config = app::fixtures_dir() + "/sim/four_units.yaml";
  o.sim_events.push_back({5.0, [](bench::SimWorld& w) { w.magnetometer(2).inject_dead(true); }});
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.units.size(), 4u);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);  // the worst unit's
  for (const auto& u : r.units) {
    if (u.serial == "2300R-00419") {
      EXPECT_EQ(u.verdict, hilbench::core::Outcome::kAborted);
      EXPECT_NE(u.reason.find("HMR2300R 2300R-00419 on /dev/pts/"), std::string::npos) << u.reason;
      EXPECT_NE(u.reason.find("silent for 1 s"), std::string::npos) << u.reason;
    } else if (u.serial == "2300R-00923") {  // the distorted one: its offset fails the gate
      EXPECT_EQ(u.verdict, hilbench::core::Outcome::kFail) << u.reason;
      EXPECT_NE(u.reason.find("offset_in_range"), std::string::npos) << u.reason;
    } else {
      EXPECT_EQ(u.verdict, hilbench::core::Outcome::kPass) << u.serial << ": " << u.reason;
    }
  }
  // The run went on to its end: the other units have their whole profile.
  EXPECT_GT(r.simulated_seconds, 30.0);
  const auto mag = app::read_csv((fs::path(r.run_dir) / "units/2300R-00419/mag.csv").string());
  EXPECT_LT(mag.rows.back()[0], 5.0 + 7 * 10.0 / 19200);  // what it sent before it died is kept
}

TEST(Units, BadUnitConfigurationsAreRefusedWithTheirLine) {
  auto error_of = [](const std::string& yaml) {
    return error_of_loading(bench::load_sim_config, yaml);
  };
  EXPECT_EQ(error_of("units:\n  - serial_number: A1\n  - serial_number: A1\n"),
            ":3: units: serial number 'A1' twice (each unit's is its own)");
  EXPECT_EQ(error_of("units:\n  - {hard_iron_gauss: [0, 0, 0]}\n"),
            ":2: units entry: needs its serial_number");
  EXPECT_EQ(error_of("units:\n  - {serial_number: A1, device_id: 99}\n"),
            ":2: units entry: device_id: a whole number from 0 to 98");
  EXPECT_EQ(error_of("units:\n  - {serial_number: A1, colour: red}\n"),
            ":2: units entry: unknown key 'colour'");
  // The same port twice on hardware: refused before the table is even connected.
  ExternalDevices dev;
  auto o = dev.options("port_twice");
  o.magnetometer_devs = {dev.world.magnetometer_path(), dev.world.magnetometer_path()};
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kError);
  EXPECT_NE(r.reason.find("given twice"), std::string::npos) << r.reason;
  EXPECT_EQ(dev.world.server().requests(), 0u);
}

// A station file names the bench's devices for a hardware run; mistakes in it name their line.
TEST(Station, AStationFileNamesTheDevicesAndTheStation) {
  ExternalDevices dev;
  auto o = dev.options("station");
  const std::string limits = app::fixtures_dir() + "/sim/default.yaml";
  o.station_config = write_file("station.yaml",
                                "station: bench-7\n"
                                "turntable: " +
                                    dev.world.turntable_uri() +
                                    "\n"
                                    "table_config: " +
                                    limits +
                                    "\n"
                                    "magnetometers:\n"
                                    "  - {port: " +
                                    dev.world.magnetometer_path() +
                                    "}\n"
                                    "gnss: {port: " +
                                    dev.world.gnss_path() + "}\n");
  o.turntable_uri.clear(), o.magnetometer_devs.clear(), o.gnss_dev.clear(), o.table_config.clear();
  o.station = "unknown";
  bool asked = false;
  o.confirm_motion = [&](const bench::Profile&, const std::string& uri) {
    asked = uri == dev.world.turntable_uri();
    return false;
  };
  const auto r = bench::run_profile(o);
  EXPECT_TRUE(asked);
  EXPECT_EQ(r.reason, "motion not confirmed by the operator: nothing moved");
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  EXPECT_EQ(man["station"], "bench-7");
  EXPECT_EQ(man["host"]["devices"]["hmr2300r"], dev.world.magnetometer_path());
}

// A station file that does not load is the one problem said: not also "needs --table-config",
// which the file names (it once followed every broken station file on the hardware path).
TEST(Station, ABrokenStationFileIsTheOneProblemARunIsToldOf) {
  auto o = short_run("station_broken");
  o.sim = false;
  o.station_config = write_file("broken_station.yaml",
                                "station: s\nturntable: modbus-tcp://127.0.0.1:502?unit=1\n"
                                "table_config: " +
                                    app::fixtures_dir() +
                                    "/sim/default.yaml\n"
                                    "magnetometers:\n  - {port: /dev/ttyUSB0}\n"
                                    "gnss: {port: /dev/ttyUSB0}\n");
  const std::string why = refused_before_anything(o);
  EXPECT_NE(why.find("broken_station.yaml:6: port /dev/ttyUSB0 is a magnetometer's"),
            std::string::npos)
      << why;
  EXPECT_EQ(why.find("table-config"), std::string::npos) << why;
}

TEST(Station, MistakesInAStationFileAreRefusedWithTheirLine) {
  const std::string limits = app::fixtures_dir() + "/sim/default.yaml";
  auto error_of = [](const std::string& yaml) {
    return error_of_loading(bench::load_station_file, yaml);
  };
  const std::string head =
      "station: s\nturntable: modbus-tcp://127.0.0.1:502?unit=1\n"
      "table_config: " +
      limits + "\n";
  EXPECT_EQ(error_of(head + "magnetometers:\n  - {port: /dev/ttyUSB0}\n  - {port: /dev/ttyUSB0}\n"
                            "gnss: {port: /dev/ttyUSB2}\n"),
            ":6: port /dev/ttyUSB0 listed twice (one unit a port)");
  EXPECT_EQ(error_of(head + "magnetometers:\n  - {port: /dev/ttyUSB0, device_id: 120}\n"
                            "gnss: {port: /dev/ttyUSB2}\n"),
            ":5: device_id: a whole number from 0 to 98");
  EXPECT_EQ(error_of(head + "magnetometers:\n  - {port: /dev/ttyUSB0, model: hmc5883}\n"
                            "gnss: {port: /dev/ttyUSB2}\n"),
            ":5: no magnetometer model 'hmc5883' (known: hmr2300r)");
  EXPECT_EQ(error_of(head + "magnetometers:\n  - {port: /dev/ttyUSB0, baud: 12345}\n"
                            "gnss: {port: /dev/ttyUSB2}\n"),
            ":5: baud: '12345' is not a serial baud rate");
  EXPECT_EQ(error_of(head + "magnetometers:\n  - {port: /dev/ttyUSB0}\n"
                            "gnss: {port: /dev/ttyUSB0}\n"),
            ":6: port /dev/ttyUSB0 is a magnetometer's");
  EXPECT_EQ(error_of("station: s\nturntable: ftp://x\ntable_config: " + limits +
                     "\nmagnetometers:\n  - {port: /dev/ttyUSB0}\ngnss: {port: /dev/ttyUSB2}\n")
                .substr(0, 13),
            ":2: turntable");
}

// A simulated run on a station's layout: the sim config's units take the station's places in
// order; one unit more than it declares, or a unit on a shared line where the station's place is a
// port of its own, is refused before anything moves.
TEST(Station, SimulatedUnitsMustFitTheStationsPlaces) {
  const std::string two_ports =
      write_file("two_places.yaml",
                 "station: line-3\nturntable: modbus-tcp://127.0.0.1:1502?unit=1\n"
                 "table_config: " +
                     app::fixtures_dir() + "/sim/default.yaml\n" +
                     "magnetometers:\n  - {port: /dev/ttyUSB0}\n  - {port: /dev/ttyUSB1}\n"
                     "gnss: {port: /dev/ttyUSB2}\n");
  auto o = short_run("station_sim_ok");
  o.station_config = two_ports;
  o.station = "unknown";
  o.db_path.clear();
  auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  EXPECT_EQ(load(fs::path(r.run_dir) / "manifest.json")["station"], "line-3");

  // The reason a sim config on this station is refused with, nothing having moved.
  auto refusal = [&](const std::string& name, const std::string& sim_config) {
    auto run = short_run(name);
    run.station_config = two_ports;
    run.sim_config = app::fixtures_dir() + "/sim/" + sim_config;
    return refused_before_anything(run);
  };
  const std::string more = refusal("station_sim_more", "four_units.yaml");
  EXPECT_NE(more.find("four_units.yaml:"), std::string::npos) << more;
  EXPECT_NE(more.find("unit 3 (2300R-00"), std::string::npos) << more;
  EXPECT_NE(more.find("is more units than the station declares (2 magnetometers in"),
            std::string::npos)
      << more;

  const std::string bus = refusal("station_sim_bus", "rs485_bus.yaml");
  EXPECT_NE(bus.find("unit 1 ("), std::string::npos) << bus;
  EXPECT_NE(bus.find("is on a shared line where the station's place at " + two_ports + ":5"),
            std::string::npos)
      << bus;
}

TEST(Units, FourUnitRunsAreTheSameEveryTimeBesideBusyProcesses) {
  std::vector<bench::RunResult> runs;
  for (const char* name : {"four_a", "four_b"}) {
    auto o = short_run(name);
    o.sim_config = app::fixtures_dir() + "/sim/four_units.yaml";
    o.db_path.clear();
    hilbench::testing::CpuBurners burn(2, 120);
    runs.push_back(bench::run_profile(o));
  }
  const fs::path a(runs[0].run_dir), b(runs[1].run_dir);
  for (const auto& u : runs[0].units)
    for (const char* f : {"mag.csv", "truth.csv", "filtered.csv", "calibration.json",
                          "raw/hmr2300r.bin", "raw/hmr2300r.idx.csv"}) {
      const fs::path rel = fs::path("units") / u.serial / f;
      EXPECT_FALSE(slurp(a / rel).empty()) << rel;
      EXPECT_TRUE(slurp(a / rel) == slurp(b / rel)) << rel << " differs between two runs";
    }
  EXPECT_EQ(load(a / "results.json"), load(b / "results.json"));
}

// The RS-485 version of the HMR2300R shares one pair by device ID: four units on one line, polled
// in turn at the rate the line's baud allows, each with its own results.
TEST(Units, FourUnitsOnOneRs485LineArePolledByDeviceId) {
  auto o = short_run("rs485");
  o.sim_config = app::fixtures_dir() + "/sim/rs485_bus.yaml";
  o.db_path.clear();
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.units.size(), 4u);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const fs::path d(r.run_dir);
  const auto man = load(d / "manifest.json");
  for (const auto& u : man["units"]) {
    // 4 polls a round, each 13 bytes at 19200 baud and the unit's 2 ms turnaround (8.8 ms): 28
    // rounds a second.
    EXPECT_EQ(u["rate_hz"], 28.0) << u["serial"];
    EXPECT_EQ(u["line"]["polled"], true);
    EXPECT_EQ(u["counts"]["mag_samples_sent"], u["counts"]["mag_samples"]) << u["serial"];
    const auto res = load(d / u["dir"].get<std::string>() / "results.json");
    for (const auto& m : res["measurements"]) {
      if (m["name"] == "mag_rate_hz") {
        EXPECT_NEAR(m["value"].get<double>(), 28.0, 0.1);
      }
    }
  }
  const auto cal = load(d / "units/2300R-01102/calibration.json");
  EXPECT_NEAR(cal["offset"][1].get<double>(), 0.10, 0.01);
  // The captures replay to the same numbers.
  EXPECT_EQ(expect_reanalysis_equal(r)["verdict"], "PASS");
}

TEST(Units, BusConfigurationsAreCheckedWithTheirLine) {
  auto sim_error = [](const std::string& yaml) {
    return error_of_loading(bench::load_sim_config, yaml);
  };
  EXPECT_EQ(sim_error("units:\n  - {serial_number: A, bus: b, device_id: 3}\n"
                      "  - {serial_number: B, bus: b, device_id: 3}\n"),
            ":3: units: device_id 3 twice on bus 'b' (line 2)");
  EXPECT_EQ(sim_error("units:\n  - {serial_number: A, bus: b}\n"),
            ":2: units entry: a unit on a bus needs its device_id");
  const std::string head =
      "station: s\nturntable: modbus-tcp://127.0.0.1:502?unit=1\n"
      "table_config: " +
      app::fixtures_dir() + "/sim/default.yaml\n";
  auto station_error = [](const std::string& yaml) {
    return error_of_loading(bench::load_station_file, yaml);
  };
  EXPECT_EQ(
      station_error(head + "magnetometers:\n  - {bus: /dev/ttyUSB0, device_id: 1}\n"
                           "  - {bus: /dev/ttyUSB0, device_id: 1}\ngnss: {port: /dev/ttyUSB2}\n"),
      ":6: device_id 1 twice on bus /dev/ttyUSB0");
  EXPECT_EQ(station_error(head + "magnetometers:\n  - {bus: /dev/ttyUSB0, device_id: 1}\n"
                                 "  - {port: /dev/ttyUSB0}\ngnss: {port: /dev/ttyUSB2}\n"),
            ":6: port /dev/ttyUSB0 is a bus's (line 5)");
  EXPECT_EQ(
      station_error(head + "magnetometers:\n  - {bus: /dev/ttyUSB0}\ngnss: {port: /dev/ttyUSB2}\n"),
      ":5: bus: a unit on a bus needs its device_id");
}

// A spin on the roll axis (the paper's projectile case) sees one great circle of the sphere: its
// calibration fails the coverage gate, and so does the run (before: "PASS - all measurements
// within limits"). A profile that marks the gate informational passes with the gate reported.
TEST(Verdicts, ASpinsFailedCoverageGateFailsTheRunUnlessMarkedInformational) {
  const std::string spin = R"(name: spin
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 5}
steps:
  - move: {roll_deg: 0, pitch_deg: 30, yaw_deg: 20}
  - rate: {axis: roll, rate_dps: 180, duration_s: 8, accel_dps2: 400}
limits:
  - {name: mag_samples_lost, unit: samples, high: 0}
)";
  auto o = short_run("spin_gate");
  o.profile_path = write_file("spin.yaml", spin);
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kFail) << r.reason;
  EXPECT_NE(r.reason.find("calibration gate sphere_coverage failed"), std::string::npos)
      << r.reason;
  const auto res = load(fs::path(r.run_dir) / "results.json");
  EXPECT_EQ(res["verdict"], "FAIL");
  bool reported = false;
  for (const auto& g : res["calibration"]["gates"])
    reported = reported || (g["name"] == "sphere_coverage" && !g["pass"].get<bool>());
  EXPECT_TRUE(reported) << res["calibration"].dump();

  auto info = short_run("spin_informational");
  info.profile_path =
      write_file("spin_info.yaml", spin + "informational_gates: [sphere_coverage]\n");
  const auto ri = bench::run_profile(info);
  EXPECT_EQ(ri.outcome, hilbench::core::Outcome::kPass) << ri.reason;
}

// Issue 15 item 9: the paper's attitude solution as run measurements. The shipped spin profile on a
// world whose receiver moves: eqs 4-6 give each roll rate step's spin rate from the magnetometer,
// eq 3 its roll, eq 2 the flight path from the receiver's velocity; a re-analysis gives the same.
TEST(Spin, TheMagnetometerMeasuresTheSpinRateAndTheReceiverItsPath) {
  auto o = short_run("spin_paper");
  o.profile_path = app::fixtures_dir() + "/profiles/spin.yaml";
  o.sim_config = app::fixtures_dir() + "/sim/moving_receiver.yaml";
  const auto r = bench::run_profile(o);
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  const fs::path d(r.run_dir);
  const auto res = load(d / "results.json");
  const auto& steps = res["spin"]["steps"];
  ASSERT_EQ(steps.size(), 3u) << res["spin"].dump();
  const int lines[] = {15, 16, 17};
  const double rates_dps[] = {90, 180, -270};
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(steps[i]["line"], lines[i]);
    EXPECT_EQ(steps[i]["commanded_dps"], rates_dps[i]);
    // Signed like the table's rate (a flipped eq 4-6 phase would be -200 %), within 0.1 %.
    EXPECT_NEAR(steps[i]["magnetometer_dps"].get<double>(), rates_dps[i],
                0.001 * std::abs(rates_dps[i]));
    EXPECT_GT(steps[i]["t_end_s"].get<double>() - steps[i]["t_start_s"].get<double>(), 5.0);
  }
  std::map<std::string, double> m;
  for (const auto& x : res["measurements"]) m[x["name"]] = x["value"].get<double>();
  double worst_pct = 0;
  for (const auto& st : steps)
    if (std::abs(st["error_pct"].get<double>()) > std::abs(worst_pct))
      worst_pct = st["error_pct"].get<double>();
  EXPECT_EQ(m.at("spin_rate_error_pct"), worst_pct);  // the worst step's, sign kept
  EXPECT_LT(m.at("spin_roll_rms_deg"), 1.0);          // eq 3 while spinning, filtered
  // 120 m/s north, 50 east, 20 up (fixtures/sim/moving_receiver.yaml): 8.746 deg, 22.620 deg.
  EXPECT_NEAR(res["gnss_path"]["truth_pitch_deg"].get<double>(), 8.746, 0.001);
  EXPECT_NEAR(res["gnss_path"]["truth_heading_deg"].get<double>(), 22.620, 0.001);
  EXPECT_LT(std::abs(m.at("path_pitch_error_deg")), 0.05);  // UBX NAV-PVT: mm/s velocities
  EXPECT_LT(std::abs(m.at("heading_error_deg")), 0.05);
  bench::reanalyze(r.run_dir, (d / "reanalysis").string());
  const auto again = load(d / "reanalysis/results.json");
  EXPECT_EQ(again["spin"], res["spin"]);
  EXPECT_EQ(again["gnss_path"], res["gnss_path"]);

  // A static receiver has no path: the measurements are absent, not zero.
  auto still = short_run("spin_static");
  still.profile_path = write_file("spin_static.yaml", R"(name: spin_static
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 5}
steps:
  - sphere_coverage: {points: 16, hold_s: 0.3}
  - rate: {axis: roll, rate_dps: 120, duration_s: 4, accel_dps2: 400}
)");
  const auto rs = bench::run_profile(still);
  const auto res_still = load(fs::path(rs.run_dir) / "results.json");
  EXPECT_FALSE(res_still.contains("gnss_path"));
  ASSERT_EQ(res_still["spin"]["steps"].size(), 1u);
  EXPECT_NEAR(res_still["spin"]["steps"][0]["magnetometer_dps"].get<double>(), 120, 0.12);
}
