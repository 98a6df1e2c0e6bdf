// The lockstep clock's contract: time moves only when every participant waits, jumps to the next
// deadline, wakes one participant at a time in join order, holds still while a counted wire has
// unread bytes, and names a participant that never yields instead of hanging.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/core/clock.hpp"
#include "hilbench/core/serial.hpp"

using namespace hilbench;
using core::kNever;

namespace {
// A lockstep clock with short guards whose stall report the test can read.
struct GuardedClock {
  std::mutex m;
  std::string told;
  core::LockstepClock clock;
  GuardedClock(double guard_wall_s, double deadlock_wall_s)
      : clock(options(guard_wall_s, deadlock_wall_s)) {}
  core::LockstepClock::Options options(double guard_wall_s, double deadlock_wall_s) {
    core::LockstepClock::Options o;
    o.guard_wall_s = guard_wall_s;
    o.deadlock_wall_s = deadlock_wall_s;
    o.on_stall = [this](const std::string& why) {
      std::lock_guard<std::mutex> g(m);
      told = why;
    };
    return o;
  }
  std::string report() {
    std::lock_guard<std::mutex> g(m);
    return told;
  }
};
}  // namespace

TEST(LockstepClock, JumpsToTheNextDeadlineAndWakesInJoinOrder) {
  core::LockstepClock clock;
  std::mutex m;
  std::vector<std::string> order;
  {
    core::Member main(clock, "test");
    auto log = [&](const std::string& what) {
      std::lock_guard<std::mutex> g(m);
      order.push_back(what + "@" + std::to_string(clock.now_s()));
    };
    core::Thread a(clock, "a", [&] {
      clock.sleep_until_s(2.0);
      log("a");
      clock.sleep_until_s(3.0);
      log("a");
    });
    core::Thread b(clock, "b", [&] {
      clock.sleep_until_s(2.0);  // the same instant as a: after a, which joined first
      log("b");
      clock.sleep_until_s(2.5);
      log("b");
    });
    const auto wall0 = std::chrono::steady_clock::now();
    clock.sleep_until_s(10.0);
    // 10 s of virtual time did not wait 10 s of wall time (the bound is wide: a loaded host may
    // take its time to schedule the three threads; a clock that waited would take 10 s).
    EXPECT_LT(std::chrono::steady_clock::now() - wall0, std::chrono::seconds(5));
    EXPECT_DOUBLE_EQ(clock.now_s(), 10.0);
  }
  const std::vector<std::string> want = {"a@2.000000", "b@2.000000", "b@2.500000", "a@3.000000"};
  EXPECT_EQ(order, want);
}

TEST(LockstepClock, TimeStandsStillWhileSomeoneRuns) {
  core::LockstepClock clock;
  core::Member main(clock, "test");
  core::Thread sleeper(clock, "sleeper", [&] { clock.sleep_until_s(1.0); });
  // The test thread is a participant that has not waited yet: no time may pass, however long.
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(clock.now_s(), 0.0);
  clock.sleep_until_s(1.0);
  EXPECT_DOUBLE_EQ(clock.now_s(), 1.0);
}

TEST(LockstepClock, UnreadBytesOnACountedPtyHoldTime) {
  // Bytes sent to a reader that does not read them hold time still: here for good, since the
  // reader waits for a deadline instead of its port, and the report names the wire.
  GuardedClock guarded(30, 0.3);
  auto& clock = guarded.clock;
  core::PtyPair pty(&clock);
  core::SerialPort port(pty.slave_path(), 19200, &clock);
  std::atomic<double> woke_at{-1};
  {
    core::Member main(clock, "test");
    std::atomic<bool> go{true};
    pty.write_all("hello", go);
    core::Thread reader(clock, "reader", [&] {
      clock.sleep_until_s(1.0);
      woke_at = clock.now_s();
    });
    clock.sleep_until_s(2.0);
  }
  const std::string told = guarded.report();
  EXPECT_NE(told.find("stalled at 0.000000 s"), std::string::npos) << told;
  EXPECT_NE(told.find(pty.slave_path() + " (device to host): 5 unread"), std::string::npos) << told;
  EXPECT_GE(woke_at.load(), 1.0);  // then on wall time from where it stood
}

TEST(LockstepClock, ARepliedCommandIsReadAtTheInstantItWasSent) {
  core::LockstepClock clock;
  core::Member main(clock, "test");
  core::PtyPair pty(&clock);
  core::SerialPort port(pty.slave_path(), 19200, &clock);
  std::atomic<bool> run{true};
  core::Thread device(clock, "device", [&] {
    uint8_t b[16];
    while (run) {
      clock.wait_fd(pty.master_fd(), POLLIN, kNever);
      if (pty.read(b, sizeof b) > 0) pty.write_all("OK\r", run);
    }
  });
  clock.sleep_until_s(0.5);
  port.write("*99WE\r");
  uint8_t b[8];
  size_t n = 0;
  while (n < 3) n += port.read_until(b + n, sizeof b - n, 10.0);
  EXPECT_DOUBLE_EQ(clock.now_s(), 0.5);  // no time passed between command and reply
  run = false;
}

TEST(LockstepClock, ConditionNotifyRunsTheWaiterBeforeTimeMoves) {
  core::LockstepClock clock;
  core::Member main(clock, "test");
  core::Condition cond(clock);
  std::mutex m;
  bool ready = false;
  double woke_at = -1;
  core::Thread waiter(clock, "waiter", [&] {
    std::unique_lock<std::mutex> lk(m);
    EXPECT_TRUE(cond.wait_until(lk, 100.0, [&] { return ready; }));
    woke_at = clock.now_s();
  });
  clock.sleep_until_s(3.0);
  {
    std::lock_guard<std::mutex> g(m);
    ready = true;
  }
  cond.notify_all();
  clock.sleep_until_s(4.0);
  waiter.join();
  EXPECT_DOUBLE_EQ(woke_at, 3.0);
  // A deadline with no notify: false at exactly the deadline.
  std::unique_lock<std::mutex> lk(m);
  EXPECT_FALSE(cond.wait_until(lk, 7.5, [] { return false; }));
  EXPECT_DOUBLE_EQ(clock.now_s(), 7.5);
}

TEST(LockstepClock, TimersRunAtTheirInstantWithoutAThread) {
  core::LockstepClock clock;
  core::Member main(clock, "test");
  std::vector<double> at;
  core::Timer timer(clock, "tick", [&] {
    at.push_back(clock.now_s());
    if (at.size() < 3) timer.arm(clock.now_s() + 0.25);
  });
  timer.arm(1.0);
  clock.sleep_until_s(5.0);
  EXPECT_EQ(at, (std::vector<double>{1.0, 1.25, 1.5}));
}

// A participant's state, as docs/lockstep.md gives it: threads run and wait until they leave,
// timers wait and fire; only running and firing hold time; nothing comes back from leaving.
TEST(LockstepClock, AParticipantMovesOnlyAlongItsStates) {
  using S = core::LockstepClock::State;
  const S all[] = {S::kNew, S::kRunning, S::kWaiting, S::kFiring, S::kLeft};
  int moves = 0;
  for (S from : all)
    for (S to : all) moves += core::LockstepClock::may_become(from, to);
  EXPECT_EQ(moves, 8);
  EXPECT_TRUE(core::LockstepClock::may_become(S::kWaiting, S::kFiring));
  EXPECT_FALSE(core::LockstepClock::may_become(S::kRunning, S::kFiring));  // a thread never fires
  EXPECT_FALSE(core::LockstepClock::may_become(S::kFiring, S::kLeft));  // removal waits the fn out
  EXPECT_FALSE(core::LockstepClock::may_become(S::kLeft, S::kRunning));
  EXPECT_TRUE(core::LockstepClock::holds_time(S::kFiring));
  EXPECT_FALSE(core::LockstepClock::holds_time(S::kWaiting));

  // Seen from inside: while a timer's fn runs it is firing and the thread it runs in is waiting.
  core::LockstepClock clock;
  core::Member main(clock, "test");
  std::string seen;
  core::Timer timer(clock, "tick", [&] { seen = clock.describe(); });
  timer.arm(1.0);
  clock.sleep_until_s(2.0);
  EXPECT_NE(seen.find("test: sleeping until 2.000000 s"), std::string::npos) << seen;
  EXPECT_NE(seen.find("tick: firing"), std::string::npos) << seen;
  EXPECT_NE(clock.describe().find("tick: not armed"), std::string::npos) << clock.describe();
}

TEST(LockstepClock, AParticipantThatNeverYieldsIsNamedNotAHang) {
  GuardedClock guarded(0.5, 2);
  auto& clock = guarded.clock;
  core::Member main(clock, "test");
  std::atomic<bool> spin{true};
  core::Thread hog(clock, "busy hog", [&] {
    while (spin) std::this_thread::sleep_for(std::chrono::milliseconds(5));  // never waits
  });
  const auto wall0 = std::chrono::steady_clock::now();
  clock.sleep_until_s(1.0);  // returns once the guard has broken the lockstep
  EXPECT_LT(std::chrono::steady_clock::now() - wall0, std::chrono::seconds(10));
  spin = false;
  hog.join();
  const std::string told = guarded.report();
  EXPECT_NE(told.find("a participant never yields"), std::string::npos) << told;
  EXPECT_NE(told.find("busy hog: running"), std::string::npos) << told;
  EXPECT_EQ(clock.stall(), told);
}

TEST(LockstepClock, EveryoneWaitingWithNoDeadlineIsADeadlockReport) {
  GuardedClock guarded(30, 0.3);
  auto& clock = guarded.clock;
  core::Condition never(clock);
  std::mutex m;
  core::Thread lonely(clock, "lonely", [&] {
    std::unique_lock<std::mutex> lk(m);
    never.wait_until(lk, kNever);
  });
  // This thread is no participant: it waits passively until the report.
  for (int i = 0; i < 500 && guarded.report().empty(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const std::string told = guarded.report();
  EXPECT_NE(told.find("every participant waits for another"), std::string::npos) << told;
  EXPECT_NE(told.find("lonely: waiting for an event with no deadline"), std::string::npos) << told;
  lonely.interrupt();
}

// The pace counts from the clock's making: the wall time is taken before it, so that the check
// holds exactly however long the host holds this thread up in between (CI on a loaded host once
// took 16 ms there, with the wall time taken after: 0.184 s measured, the clock right).
TEST(LockstepClock, PacedRunsNoFasterThanAsked) {
  core::LockstepClock::Options o;
  o.pace = 10;  // 10 simulated seconds per wall second at most
  const auto wall0 = std::chrono::steady_clock::now();
  core::LockstepClock clock(o);
  core::Member main(clock, "test");
  clock.sleep_until_s(2.0);
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  EXPECT_GE(wall_s, 0.2);
  EXPECT_DOUBLE_EQ(clock.now_s(), 2.0);
}

// A transmitter stopped while its timer delivers: a fire() that began as stop() ran must not arm
// the timer stop() is destroying (its unique_ptr is null by then). CI's `doctor --sim` died of
// exactly that, SIGSEGV in Timer::arm from UartTx::fire, when the simulated receiver stopped in
// the middle of its NMEA burst. Many short lives on the host's clock, each stopped mid-message.
TEST(UartTx, StoppedWhileDeliveringNeverTouchesItsTimerAgain) {
  hilbench::core::WallClock clock(1.0);
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> wait_us(0, 600);
  uint64_t delivered = 0;
  for (int i = 0; i < 5000; ++i) {
    std::atomic<uint64_t> pieces{0};
    hilbench::core::UartTx tx(clock, "test uart", 921600, 4096,
                              [&](const std::string&, int, double, int) { ++pieces; });
    ASSERT_TRUE(tx.send(std::string(1024, 'x'), clock.now_s()));
    std::this_thread::sleep_for(std::chrono::microseconds(wait_us(rng)));
    tx.stop();
    delivered += pieces.load();
  }
  // Stopped mid-message: some pieces went out, not every message whole (64 pieces each).
  EXPECT_GT(delivered, 0u);
  EXPECT_LT(delivered, 5000u * 64);
}
