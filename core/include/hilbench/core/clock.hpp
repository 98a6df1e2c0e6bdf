#pragma once
// Time is a dependency: everything that waits takes the clock it is given and waits through it,
// never behind its back.
//
// WallClock: the host's monotonic clock: scale 1 on hardware, a multiple of it for a simulator that
// serves clients which are not in lockstep (`hilbench sim turntable`).
//
// LockstepClock: virtual time for simulated runs (docs/lockstep.md). It moves only when every
// participant (a thread registered with it: a simulator, a logger, the run engine) waits in one of
// its calls and nothing sent on a counted wire (a pty direction, a CAN bus direction) is unread.
// Then it wakes the next participant that is due, one at a time in the order they joined, jumping
// to the earliest deadline (while only simulated devices' outputs wait to be read, other devices'
// timers of the same instant may run). Whatever the host's load, the same inputs give the same run.
#include <poll.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace hilbench::core {

/// A deadline that never comes.
inline constexpr double kNever = std::numeric_limits<double>::infinity();

class Condition;
class Timer;

/// One direction of a byte or frame stream between two participants of a lockstep clock. While
/// something sent on it is unread, the clock holds time still: a reply or a sample is always read
/// at the instant it was sent, however slowly the host delivers it.
class Wire {
 public:
  explicit Wire(std::string name) : name_(std::move(name)) {}
  const std::string& name() const { return name_; }
  /// A simulated device's output, read by the bench: what waits on it never changes what another
  /// device's timer does at the same instant, so such timers may run while it is unread.
  void set_device_output() { device_output_ = true; }
  bool device_output() const { return device_output_; }
  /// The reading end starts reading: `flush` discards what waits unread (sent before anyone
  /// listened, which a real port never delivers either) and counting starts.
  void attach(const std::function<void()>& flush = {});
  /// The reading end stops: what it left unread no longer holds time.
  void detach();
  /// Runs `write` (returns the count written, <= 0 for none) with the wire locked, so attach()
  /// never splits a write from its count; counts it while a reader is attached.
  long send(const std::function<long()>& write);
  /// As send(), but only while a reader is attached: what is sent to nobody is lost, as on a line
  /// no one listens to (nullopt, and `write` is not run).
  std::optional<long> send_to_reader(const std::function<long()>& write);
  void received(uint64_t n);
  /// Sent while a reader was attached and not yet read.
  uint64_t pending() const;

 private:
  std::string name_;
  std::atomic<bool> device_output_{false};
  mutable std::mutex m_;
  bool attached_ = false;
  uint64_t sent_ = 0, received_ = 0;
};

class Clock {
 public:
  struct Party;  // a participant thread (clock.cpp)

  virtual ~Clock() = default;
  /// Seconds since the clock started: virtual (lockstep) or wall-derived.
  virtual double now_s() const = 0;
  int64_t now_ns() const;
  /// Blocks until now_s() >= t_s, or until the thread is interrupted (Thread::interrupt).
  virtual void sleep_until_s(double t_s) = 0;
  void sleep_for_s(double dt_s);
  /// poll(2) on this clock's time: waits until an event on `fds` or until deadline_s. Returns
  /// poll's count with revents filled in (0: the deadline came, or an interrupt), -1 and errno on
  /// error.
  virtual int wait_fds(pollfd* fds, size_t n, double deadline_s) = 0;
  /// One descriptor: true when it has an event (revents in *revents if given).
  bool wait_fd(int fd, short events, double deadline_s, short* revents = nullptr);
  /// The wire of that name (both ends name it alike); null on a clock that does not count wires.
  virtual Wire* wire(const std::string& name);
  /// True when time is virtual (no wait depends on the host's speed).
  virtual bool is_virtual() const { return false; }

 protected:
  friend class Condition;
  friend class Timer;
  friend class Thread;
  friend class Member;
  /// Registers a participant, running (not waiting). The caller holds the returned reference until
  /// the participant has left and no one can interrupt it any more.
  virtual std::shared_ptr<Party> join(std::string name) = 0;
  virtual void leave(Party& p) = 0;
  /// Wakes p from its current clock wait, or makes its next one return at once.
  virtual void interrupt(Party& p) = 0;
  /// With `lock` held by the caller: releases it, waits for a notify or deadline_s, relocks.
  /// Returns false when the deadline has passed.
  virtual bool wait_condition(Condition& c, std::unique_lock<std::mutex>& lock,
                              double deadline_s) = 0;
  virtual void notify_condition(Condition& c) = 0;
  /// Timers: the clock runs t.fn_ at the instant it is armed for.
  virtual void timer_add(Timer& t) = 0;
  virtual void timer_arm(Timer& t, double t_s) = 0;
  virtual void timer_remove(Timer& t) = 0;
  /// The calling thread's party on this clock, or null.
  Party* mine() const;
  static void set_current(Party* p);
};

/// The host's monotonic clock, `scale` times faster (scale >= 0.001; 1 = real time).
class WallClock final : public Clock {
 public:
  explicit WallClock(double scale = 1.0);
  double scale() const { return scale_; }
  double now_s() const override;
  void sleep_until_s(double t_s) override;
  int wait_fds(pollfd* fds, size_t n, double deadline_s) override;

 protected:
  std::shared_ptr<Party> join(std::string name) override;
  void leave(Party& p) override;
  void interrupt(Party& p) override;
  bool wait_condition(Condition& c, std::unique_lock<std::mutex>& lock, double deadline_s) override;
  void notify_condition(Condition& c) override;
  void timer_add(Timer& t) override;
  void timer_arm(Timer& t, double t_s) override;
  void timer_remove(Timer& t) override;

 private:
  std::chrono::steady_clock::time_point wall_at(double t_s) const;
  std::chrono::steady_clock::time_point start_;
  double scale_;
};

class LockstepClock final : public Clock {
 public:
  struct Options {
    /// 0: as fast as the host allows; K > 0: virtual time paced to at most K x real time.
    double pace = 0;
    /// No participant woken for this long (wall seconds): one never yields. Reported, not a hang.
    double guard_wall_s = 30;
    /// Every participant waiting with no deadline for this long (wall seconds): nothing can ever
    /// happen again.
    double deadlock_wall_s = 2;
    /// Told once when the clock stalls, with who held it. The clock then runs on wall time from
    /// where it stood, so the run can stop and keep what it logged.
    std::function<void(const std::string&)> on_stall;
  };
  LockstepClock();
  explicit LockstepClock(Options options);
  ~LockstepClock() override;

  double now_s() const override;
  void sleep_until_s(double t_s) override;
  int wait_fds(pollfd* fds, size_t n, double deadline_s) override;
  Wire* wire(const std::string& name) override;
  bool is_virtual() const override { return true; }

  /// Participants and wires as they stand, e.g. "hmr2300r logger: waiting on fds until 3.2 s".
  std::string describe() const;
  /// The stall report, once the guard found one ("" otherwise).
  std::string stall() const;
  /// Instants scheduled so far (a participant woken by the clock).
  uint64_t wakes() const { return wakes_.load(); }

  /// Where a participant stands. A thread joins running and alternates between running and
  /// waiting (in one of the clock's waits) until it leaves; a timer is added waiting and fires
  /// (its function runs, in whichever thread reached its instant) and waits again until it is
  /// removed. Running and firing hold time still; time moves only when no one does.
  enum class State : uint8_t { kNew, kRunning, kWaiting, kFiring, kLeft };
  static constexpr bool holds_time(State s) { return s == State::kRunning || s == State::kFiring; }
  /// The only moves a participant makes (anything else is a bug in the clock, and aborts).
  static constexpr bool may_become(State from, State to) {
    switch (from) {
      case State::kNew:
        return to == State::kRunning || to == State::kWaiting;
      case State::kRunning:
        return to == State::kWaiting || to == State::kLeft;
      case State::kWaiting:
        return to == State::kRunning || to == State::kFiring || to == State::kLeft;
      case State::kFiring:
        return to == State::kWaiting;
      case State::kLeft:
        return false;
    }
    return false;
  }

 protected:
  std::shared_ptr<Party> join(std::string name) override;
  void leave(Party& p) override;
  void interrupt(Party& p) override;
  bool wait_condition(Condition& c, std::unique_lock<std::mutex>& lock, double deadline_s) override;
  void notify_condition(Condition& c) override;
  void timer_add(Timer& t) override;
  void timer_arm(Timer& t, double t_s) override;
  void timer_remove(Timer& t) override;

 private:
  void schedule_locked(std::unique_lock<std::mutex>& lk);
  void wake_locked(Party& p);
  void idle_locked(Party& p, double deadline_s, int kind, std::unique_lock<std::mutex>& lk);
  void busy_again_locked(Party& p);
  /// Every state change goes through here: checks the move and keeps busy_, the count of those
  /// holding time still, equal to the participants running or firing.
  void become_locked(Party& p, State to);
  std::string describe_locked() const;
  void guard_loop();
  void break_locked(const std::string& why);
  double wall_now_s() const;

  Options opt_;
  mutable std::mutex m_;
  std::condition_variable time_cv_;  // time moved or the clock broke: passive waiters, pacing
  std::atomic<double> now_{0.0};
  std::atomic<bool> broken_{false};
  double broken_at_s_ = 0;
  std::chrono::steady_clock::time_point wall0_, broken_wall_;
  size_t busy_ = 0;  // participants whose state holds_time (become_locked alone changes it)
  bool pacing_ = false;
  uint64_t next_order_ = 0;
  std::vector<Party*> parties_;  // in join order
  std::map<std::string, std::unique_ptr<Wire>> wires_;
  std::atomic<uint64_t> wakes_{0};
  std::string stall_;
  bool stop_guard_ = false;
  std::condition_variable guard_cv_;
  std::thread guard_;
};

/// A condition variable on a clock's time: waits count as waiting for the lockstep clock, and a
/// notify makes the waiter run before time can move on.
class Condition {
 public:
  explicit Condition(Clock& clock) : clock_(&clock) {}
  Condition(const Condition&) = delete;
  Condition& operator=(const Condition&) = delete;
  /// As std::condition_variable::wait_until on the clock's time; false once deadline_s passed.
  bool wait_until(std::unique_lock<std::mutex>& lock, double deadline_s) {
    return clock_->wait_condition(*this, lock, deadline_s);
  }
  /// Waits until pred() holds (true) or the deadline passed with it false (false).
  template <class Pred>
  bool wait_until(std::unique_lock<std::mutex>& lock, double deadline_s, Pred pred) {
    while (!pred())
      if (!wait_until(lock, deadline_s)) return pred();
    return true;
  }
  void notify_all() { clock_->notify_condition(*this); }

 private:
  friend class WallClock;
  friend class LockstepClock;
  Clock* clock_;
  std::condition_variable cv_;
  std::vector<Clock::Party*> waiters_;  // lockstep participants waiting (the clock's lock)
  std::atomic<uint64_t> generation_{0};
};

/// A thread that takes part in a clock's time: registered before it starts, so virtual time cannot
/// pass it by, and gone from the clock when its body returns. The destructor interrupts and joins.
class Thread {
 public:
  Thread() = default;
  Thread(Clock& clock, std::string name, std::function<void()> body);
  Thread(Thread&&) noexcept;
  Thread& operator=(Thread&&) noexcept;
  ~Thread();
  /// Wakes the thread from its clock wait (its body checks its own stop flag).
  void interrupt();
  /// interrupt(), then waits for the body to return.
  void join();
  bool joinable() const { return thread_.joinable(); }

 private:
  Clock* clock_ = nullptr;
  std::shared_ptr<Clock::Party> party_;
  std::thread thread_;
};

/// Something a simulated device does at an instant of the clock's time (its next sample, its next
/// epoch), armed for one instant at a time. On a lockstep clock it is a participant without a
/// thread: it runs in whichever participant's thread reaches that instant, while every other
/// participant waits, so no thread has to be woken for it. On a wall clock a thread of its own
/// runs it. `fn` must not wait on the clock; it may re-arm the timer.
class Timer {
 public:
  Timer(Clock& clock, std::string name, std::function<void()> fn);
  ~Timer();  // disarms and waits for a run in progress
  Timer(const Timer&) = delete;
  Timer& operator=(const Timer&) = delete;
  /// Runs fn at t_s (at once if t_s has passed); kNever disarms.
  void arm(double t_s);
  void disarm() { arm(kNever); }

 private:
  friend class WallClock;
  friend class LockstepClock;
  Clock& clock_;
  std::string name_;
  std::function<void()> fn_;
  std::shared_ptr<Clock::Party> party_;  // lockstep
  // Wall clocks: a thread of its own.
  std::mutex m_;
  std::condition_variable cv_;
  double armed_s_ = kNever;
  bool stop_ = false;
  std::thread thread_;
};

/// The calling thread as a participant of `clock` for this object's lifetime.
class Member {
 public:
  Member(Clock& clock, std::string name);
  ~Member();
  Member(const Member&) = delete;
  Member& operator=(const Member&) = delete;

 private:
  Clock& clock_;
  std::shared_ptr<Clock::Party> party_;
  Clock::Party* previous_;
};

}  // namespace hilbench::core
