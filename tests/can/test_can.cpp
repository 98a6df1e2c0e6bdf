// The turntable over SocketCAN on a real kernel: the CiA 402 client against the simulated drives
// on vcan0 (inside the QEMU guest of tests/canvm/canvm.sh, or on a lab PC's own vcan0). Every test
// uses its own node IDs so that nothing from an earlier test can answer for a later one.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <thread>

#include "hilbench/app/paths.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/bench/run.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/turntable/can.hpp"
#include "hilbench/turntable/canopen.hpp"
#include "hilbench/turntable/cia402_sim.hpp"
#include "hilbench/turntable/client.hpp"

using namespace hilbench;
using namespace hilbench::turntable;
namespace fs = std::filesystem;

namespace {

std::string can_if() {
  const char* e = std::getenv("HILBENCH_CAN_IF");
  return e && *e ? e : "vcan0";
}

std::string uri_for(const std::array<int, 3>& n) {
  return "can://" + can_if() + "?nodes=" + std::to_string(n[0]) + "," + std::to_string(n[1]) + "," +
         std::to_string(n[2]);
}

bool wait_for(const std::function<bool()>& pred, double wall_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(wall_s);
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return pred();
}

// Simulated drives and a connected client on the bus; the client's heartbeat runs.
struct Bench {
  // The guest is emulated (TCG): its timing wanders with the host's load, so the drives' watchdog
  // gets 0.5 s of wall time unless a test is about the watchdog itself.
  explicit Bench(std::array<int, 3> nodes, double time_scale = 10, bool heartbeat = true,
                 double watchdog_s = 5.0)
      : clock(time_scale), table(default_table_limits(), clock), drives(table, can_if(), nodes) {
    drives.start();
    client = make_turntable_client(uri_for(nodes), &clock);
    client->connect(watchdog_s);
    if (heartbeat) hb = std::make_unique<Heartbeat>(*client, clock, 0.2);
  }
  AxisState axis(int a) { return client->poll().axes[a]; }

  core::WallClock clock;
  SimulatedTable table;
  CanTableServer drives;
  std::unique_ptr<TurntableClient> client;
  std::unique_ptr<Heartbeat> hb;
};

AxisCommand rate(double rate_dps, double accel_dps2 = 300) {
  AxisCommand c;
  c.command = Command::kRate;
  c.rate_dps = rate_dps;
  c.accel_dps2 = accel_dps2;
  return c;
}

AxisCommand move(double target_deg, double rate_dps = 100, double accel_dps2 = 300) {
  AxisCommand c;
  c.command = Command::kMove;
  c.target_deg = target_deg;
  c.rate_dps = rate_dps;
  c.accel_dps2 = accel_dps2;
  return c;
}

template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

// Polls until a poll fails (3 s of wall time at the most); its message, or "".
std::string first_poll_error(Bench& b) {
  std::string e;
  wait_for(
      [&] {
        e = error_of([&] { b.client->poll(); });
        return !e.empty();
      },
      3);
  return e;
}

}  // namespace

TEST(CanBus, KernelHasCanAndTheInterfaceIsUp) {
  // The premise of everything below: a real kernel's CAN_RAW on a vcan interface.
  ASSERT_NO_THROW(can::Socket s(can_if()));
  EXPECT_NE(error_of([] { can::Socket s("nosuchcan9"); }).find("no such interface"),
            std::string::npos);
}

TEST(CanBus, ConnectIdentifiesTheDrivesReadsTheirLimitsAndEnablesThem) {
  Bench b({1, 2, 3});
  const TableLimits want = default_table_limits();
  for (int a = 0; a < 3; ++a) {
    EXPECT_DOUBLE_EQ(b.client->limits()[a].max_rate_dps, want[a].max_rate_dps);
    EXPECT_DOUBLE_EQ(b.client->limits()[a].max_accel_dps2, want[a].max_accel_dps2);
    EXPECT_DOUBLE_EQ(b.client->limits()[a].min_deg, want[a].min_deg);
    EXPECT_EQ(b.client->limits()[a].continuous, want[a].continuous);
  }
  const auto s = b.client->poll();
  for (int a = 0; a < 3; ++a) {
    EXPECT_TRUE(s.axes[a].flags.enabled) << a;
    EXPECT_FALSE(s.axes[a].faulted()) << a;
  }
}

TEST(CanBus, ProfilePositionMoveReachesItsTarget) {
  Bench b({4, 5, 6});
  b.client->command(1, move(10.0));
  ASSERT_TRUE(wait_for(
      [&] {
        const auto a = b.axis(1);
        return a.in_position() && std::abs(a.position_deg - 10.0) < 0.0015;
      },
      5));
  EXPECT_DOUBLE_EQ(b.axis(1).target_deg, 10.0);
  // The table's own truth agrees with what the TPDOs said.
  EXPECT_NEAR(b.table.attitude_deg(b.clock.now_s())[1], 10.0, 0.0015);
}

TEST(CanBus, ProfileVelocitySineAndHalt) {
  Bench b({7, 8, 9});
  const AxisCommand spin = rate(30);
  b.client->command(0, spin);
  ASSERT_TRUE(wait_for([&] { return std::abs(b.axis(0).rate_dps - 30.0) < 0.01; }, 5));
  EXPECT_EQ(b.axis(0).mode, turntable::Mode::kRate);
  AxisCommand sine;
  sine.command = Command::kSine;
  sine.target_deg = 5;
  sine.amplitude_deg = 10;
  sine.frequency_hz = 0.5;
  b.client->command(2, sine);
  ASSERT_TRUE(wait_for([&] { return b.axis(2).mode == turntable::Mode::kSine; }, 5));
  double lo = 1e9, hi = -1e9;
  wait_for(
      [&] {
        const double p = b.axis(2).position_deg;
        lo = std::min(lo, p);
        hi = std::max(hi, p);
        return false;
      },
      0.6);  // 6 s of drive time: three periods
  EXPECT_NEAR(hi, 15.0, 0.5);
  EXPECT_NEAR(lo, -5.0, 0.5);
  AxisCommand stop;
  stop.command = Command::kStop;
  b.client->command(0, stop);
  b.client->command(2, stop);
  ASSERT_TRUE(wait_for([&] { return b.axis(0).rate_dps == 0 && b.axis(2).rate_dps == 0; }, 5));
}

TEST(CanBus, StopAllHaltsEveryAxis) {
  Bench b({49, 50, 51});
  const AxisCommand spin = rate(40);
  b.client->command(0, spin);
  b.client->command(2, spin);
  b.client->command(1, move(60.0, 20.0));
  ASSERT_TRUE(wait_for([&] { return std::abs(b.axis(0).rate_dps - 40.0) < 0.01; }, 5));
  b.client->stop_all();
  ASSERT_TRUE(wait_for(
      [&] {
        const auto s = b.client->poll();
        return s.axes[0].rate_dps == 0 && s.axes[1].rate_dps == 0 && s.axes[2].rate_dps == 0;
      },
      5));
  EXPECT_LT(b.axis(1).position_deg, 59.0);  // the move was cut short, not finished
}

TEST(CanBus, LimitsAreCheckedBeforeSendingAndAgainByTheDrive) {
  // No heartbeat (and so no watchdog): nothing else from the client on the bus while the drives'
  // receipts are counted.
  Bench b({10, 11, 12}, 10, /*heartbeat=*/false, /*watchdog_s=*/0);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const uint64_t before = b.drives.frames_received();
  EXPECT_THROW(b.client->command(1, move(100.0)), LimitError);  // pitch window is +-90
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(b.drives.frames_received(), before);  // refused before anything was sent
  // A peer that ignores the limits: the drive refuses the set-point itself (internal limit).
  can::Socket peer(can_if());
  using namespace canopen;
  can::Frame rp2{kRpdo2 + 11, kRpdo2Len, {}};
  put_u32(&rp2.data[0], 100'000);  // 100 deg
  put_u32(&rp2.data[4], 50'000);
  peer.send(rp2);
  can::Frame rp1{kRpdo1 + 11, kRpdo1Len, {}};
  put_u16(&rp1.data[0], cw::kEnableOperationCmd);
  rp1.data[2] = 1;
  peer.send(rp1);
  put_u16(&rp1.data[0], cw::kEnableOperationCmd | cw::kNewSetPoint);
  peer.send(rp1);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  peer.send(canopen::sync());
  uint16_t status = 0;
  ASSERT_TRUE(wait_for(
      [&] {
        const auto r = peer.receive(10'000);
        if (r.kind == can::Received::Kind::kFrame && r.frame.id == kTpdo1 + 11) {
          status = get_u16(&r.frame.data[0]);
          return true;
        }
        return false;
      },
      2));
  EXPECT_TRUE(status & sw::kInternalLimit) << std::hex << status;
  EXPECT_FALSE(status & sw::kSetPointAck);
  EXPECT_NEAR(b.table.attitude_deg(b.clock.now_s())[1], 0.0, 1e-9);  // nothing moved
}

TEST(CanBus, SdoAbortIsNamedWithNodeObjectAndCode) {
  Bench b({13, 14, 15});
  b.drives.faults().sdo_abort_node = 15;
  b.drives.faults().sdo_abort_index = canopen::od::kSineFrequency;
  b.drives.faults().sdo_abort_code = canopen::abort_code::kValueTooHigh;
  AxisCommand sine;
  sine.command = Command::kSine;
  sine.amplitude_deg = 5;
  sine.frequency_hz = 0.5;
  const std::string e = error_of([&] { b.client->command(2, sine); });
  EXPECT_NE(e.find("node 15 (yaw)"), std::string::npos) << e;
  EXPECT_NE(e.find("0x2001:00 sine frequency"), std::string::npos) << e;
  EXPECT_NE(e.find("0x06090031 value of parameter written too high"), std::string::npos) << e;
  EXPECT_EQ(b.axis(2).mode, turntable::Mode::kIdle);  // and the sine never started
}

TEST(CanBus, SilentNodeIsNamed) {
  Bench b({16, 17, 18});
  b.client->poll();
  b.drives.faults().silent_node = 17;
  const std::string e = first_poll_error(b);
  ASSERT_FALSE(e.empty()) << "no poll failed within 3 s";
  EXPECT_NE(e.find("node 17 (pitch)"), std::string::npos) << e;
}

TEST(CanBus, NmtStopSilencesTheNodesPdosAndThePollNamesIt) {
  Bench b({55, 56, 57});
  b.client->poll();
  can::Socket peer(can_if());
  peer.send(canopen::nmt(canopen::NmtCommand::kStop, 56));  // stopped: no PDOs, no SDO
  const std::string e = first_poll_error(b);
  // Named by its heartbeat's NMT state, or by the missing TPDOs if the SYNC comes first.
  EXPECT_NE(e.find("node 56 (pitch)"), std::string::npos) << e;
  EXPECT_TRUE(e.find("NMT state 'stopped'") != std::string::npos ||
              e.find("no TPDO after SYNC") != std::string::npos)
      << e;
}

TEST(CanBus, HeartbeatLossIsNamedEvenWhilePdosFlow) {
  // Only the heartbeat stops (the node answers SYNC): the consumer side must notice on its own.
  Bench b({19, 20, 21});
  can::Socket peer(can_if());
  // Producer time 0 on node 20 stops its heartbeat, nothing else.
  peer.send(canopen::sdo_download(20, canopen::od::kProducerHeartbeat, 0, 0, 2));
  const std::string e = first_poll_error(b);
  ASSERT_FALSE(e.empty()) << "no poll failed within 3 s";
  EXPECT_NE(e.find("node 20 (pitch): heartbeat lost"), std::string::npos) << e;
}

TEST(CanBus, EmcyFaultIsReportedWithItsCodeAndCanBeReset) {
  Bench b({22, 23, 24});
  b.drives.faults().fault_axis = 1;
  ASSERT_TRUE(wait_for([&] { return b.axis(1).faulted(); }, 3));
  const auto a = b.axis(1);
  EXPECT_EQ(a.fault, Fault::kFollowingError);
  EXPECT_NE(b.client->fault_detail(1).find("node 23 EMCY 0x8611 following error"),
            std::string::npos)
      << b.client->fault_detail(1);
  // Motion is refused while faulted (the drive is not in "operation enabled").
  EXPECT_THROW(b.client->command(1, move(5)), TurntableError);
  AxisCommand reset;
  reset.command = Command::kFaultReset;
  b.client->command(1, reset);
  EXPECT_FALSE(b.axis(1).faulted());
  EXPECT_TRUE(b.axis(1).flags.enabled);
  EXPECT_NO_THROW(b.client->command(1, move(5)));
}

TEST(CanBus, UnexpectedPdoLengthIsNamed) {
  Bench b({25, 26, 27});
  b.drives.faults().short_tpdo_node = 25;
  const std::string e = error_of([&] { b.client->poll(); });
  EXPECT_NE(e.find("node 25 (roll): TPDO2 0x299 has 6 data bytes, expected 8"), std::string::npos)
      << e;
  EXPECT_NE(e.find("0x6064 position actual value"), std::string::npos) << e;
}

TEST(CanBus, BusOffStopsTheClient) {
  Bench b({28, 29, 30});
  b.drives.faults().bus_off = true;
  const std::string e = first_poll_error(b);
  ASSERT_FALSE(e.empty()) << "no poll failed within 3 s";
  EXPECT_NE(e.find("bus-off"), std::string::npos) << e;
}

TEST(CanBus, DrivesStopTheTableWhenTheBenchHeartbeatStops) {
  Bench b({31, 32, 33}, 10, /*heartbeat=*/false, /*watchdog_s=*/1.0);  // 1 s of drive time
  b.client->heartbeat();
  const AxisCommand spin = rate(50);
  b.client->command(0, spin);
  ASSERT_TRUE(wait_for([&] { return b.axis(0).faulted(); }, 3));
  EXPECT_EQ(b.axis(0).fault, Fault::kWatchdog);
  EXPECT_NE(b.client->fault_detail(0).find("EMCY 0x8130"), std::string::npos);
  EXPECT_TRUE(wait_for([&] { return b.axis(0).rate_dps == 0; }, 3));
}

// The run engine over CAN: the same code path as Modbus, another wire.
namespace {
bench::RunOptions can_run(const std::string& name, std::array<int, 3> nodes) {
  bench::RunOptions o;
  o.profile_path = app::fixtures_dir() + "/profiles/short.yaml";
  o.out_dir = "/tmp/hilbench_can_" + name;
  fs::remove_all(o.out_dir);
  o.sim = true;
  o.turntable_uri = uri_for(nodes);
  o.seed = 5;
  o.unit = "SN-CAN";
  o.station = "canvm";
  o.db_path = "/tmp/hilbench_can.db";
  return o;
}
nlohmann::json load(const fs::path& p) {
  return nlohmann::json::parse(std::ifstream(p));
}
// Runs the profile and, 7.5 s of simulated time in, injects a fault.
bench::RunResult run_with_fault(bench::RunOptions o, const std::function<void(CanFaults&)>& fault) {
  o.sim_events.push_back({7.5, [&fault](bench::SimWorld& w) { fault(w.can_server()->faults()); }});
  return bench::run_profile(o);
}
}  // namespace

TEST(CanRun, ShortProfilePassesOverCan) {
  const auto r = bench::run_profile(can_run("pass", {40, 41, 42}));
  ASSERT_EQ(r.outcome, hilbench::core::Outcome::kPass) << r.reason;
  // In lockstep over the bus too: the same seed, the same files.
  const auto again = bench::run_profile(can_run("pass_again", {40, 41, 42}));
  ASSERT_EQ(again.outcome, hilbench::core::Outcome::kPass) << again.reason;
  for (const char* f : {"mag.csv", "table.csv", "truth.csv", "filtered.csv", "raw/hmr2300r.bin"}) {
    std::ifstream x(fs::path(r.run_dir) / f, std::ios::binary),
        y(fs::path(again.run_dir) / f, std::ios::binary);
    const std::string a((std::istreambuf_iterator<char>(x)), std::istreambuf_iterator<char>()),
        b((std::istreambuf_iterator<char>(y)), std::istreambuf_iterator<char>());
    EXPECT_TRUE(!a.empty() && a == b) << f << " differs between two runs over CAN";
  }
  std::printf("CAN run: %.1f simulated s in %.2f s wall (%.0fx) in this guest\n",
              r.simulated_seconds, r.wall_seconds, r.simulated_seconds / r.wall_seconds);
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  EXPECT_EQ(man["host"]["devices"]["turntable"], uri_for({40, 41, 42}));
  EXPECT_GT(man["counts"]["table_polls"].get<int>(), 100);
}

TEST(CanRun, NodeFallingSilentAbortsTheRunAndKeepsTheLogs) {
  // (The stop that the engine's teardown sends is StopAllHaltsEveryAxis above.)
  const auto o = can_run("silent", {43, 44, 45});
  const auto r = run_with_fault(o, [](CanFaults& f) { f.silent_node = 45; });
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_NE(r.reason.find("node 45 (yaw)"), std::string::npos) << r.reason;
  const auto man = load(fs::path(r.run_dir) / "manifest.json");
  EXPECT_EQ(man["outcome"], "ABORTED");
  EXPECT_GT(man["counts"]["mag_samples"].get<int>(), 100);
  EXPECT_TRUE(fs::exists(fs::path(r.run_dir) / "raw/hmr2300r.bin"));
  const auto hist = bench::run_history(o.db_path, "SN-CAN");
  ASSERT_FALSE(hist.empty());
  EXPECT_EQ(hist.front().outcome, "ABORTED");
}

TEST(CanRun, EmcyAbortsTheRunWithTheAxisAndTheCode) {
  auto o = can_run("emcy", {46, 47, 48});
  o.on_sim_started = [](bench::SimWorld& w) { w.can_server()->faults().stuck_axis = 1; };
  const auto r = bench::run_profile(o);
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_NE(r.reason.find("pitch axis fault: following error"), std::string::npos) << r.reason;
  EXPECT_NE(r.reason.find("(node 47 EMCY 0x8611 following error"), std::string::npos) << r.reason;
}

TEST(CanRun, BusOffAbortsTheRun) {
  const auto r =
      run_with_fault(can_run("busoff", {52, 53, 54}), [](CanFaults& f) { f.bus_off = true; });
  EXPECT_EQ(r.outcome, hilbench::core::Outcome::kAborted);
  EXPECT_NE(r.reason.find("bus-off"), std::string::npos) << r.reason;
  EXPECT_TRUE(fs::exists(fs::path(r.run_dir) / "table.csv"));
}
