#include "hilbench/core/clock.hpp"
#include "hilbench/core/error.hpp"

#include <sys/eventfd.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace hilbench::core {

namespace {
using steady = std::chrono::steady_clock;
// Wall clocks wait in slices this long so an interrupt is seen promptly.
constexpr auto kSlice = std::chrono::milliseconds(20);
constexpr int kSliceMs = 20;

enum WaitKind { kSleep = 0, kFds = 1, kCondition = 2, kTimer = 3 };

double seconds_between(steady::time_point a, steady::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

int poll_ms_until(steady::time_point target) {
  const auto left = target - steady::now();
  if (left <= steady::duration::zero()) return 0;
  const auto ms = std::chrono::ceil<std::chrono::milliseconds>(left).count();
  return static_cast<int>(std::min<int64_t>(ms, kSliceMs));
}
}  // namespace

struct Clock::Party {
  Clock* clock = nullptr;
  std::string name;
  uint64_t order = 0;
  int efd = -1;                // eventfd: wakes a lockstep fd wait
  std::condition_variable cv;  // wakes a lockstep sleep or condition wait
  // Lockstep state, under the LockstepClock's lock: where it stands (LockstepClock::become_locked
  // alone changes it), and why its last wait ended.
  LockstepClock::State state = LockstepClock::State::kNew;
  bool woken = false, notified = false, interrupted = false;
  double deadline = kNever;
  int kind = kSleep;
  Condition* cond = nullptr;
  Timer* timer = nullptr;  // a timer's party: no thread, fn runs where it is scheduled
  bool waiting() const { return state == LockstepClock::State::kWaiting; }
  // Wall clocks.
  std::atomic<bool> wall_interrupt{false};

  ~Party() {
    if (efd >= 0) ::close(efd);
  }
};

namespace {
thread_local Clock::Party* t_current = nullptr;
}

// ---------------------------------------------------------------- Wire

void Wire::attach(const std::function<void()>& flush) {
  std::lock_guard<std::mutex> g(m_);
  if (flush) flush();
  attached_ = true;
  sent_ = received_ = 0;
}

void Wire::detach() {
  std::lock_guard<std::mutex> g(m_);
  attached_ = false;
  sent_ = received_ = 0;
}

long Wire::send(const std::function<long()>& write) {
  std::lock_guard<std::mutex> g(m_);
  const long n = write();
  if (n > 0 && attached_) sent_ += static_cast<uint64_t>(n);
  return n;
}

std::optional<long> Wire::send_to_reader(const std::function<long()>& write) {
  std::lock_guard<std::mutex> g(m_);
  if (!attached_) return std::nullopt;
  const long n = write();
  if (n > 0) sent_ += static_cast<uint64_t>(n);
  return n;
}

void Wire::received(uint64_t n) {
  std::lock_guard<std::mutex> g(m_);
  if (attached_) received_ += n;
}

uint64_t Wire::pending() const {
  std::lock_guard<std::mutex> g(m_);
  return sent_ > received_ ? sent_ - received_ : 0;
}

// ---------------------------------------------------------------- Clock

int64_t Clock::now_ns() const {
  return std::llround(now_s() * 1e9);
}

void Clock::sleep_for_s(double dt_s) {
  sleep_until_s(now_s() + std::max(0.0, dt_s));
}

bool Clock::wait_fd(int fd, short events, double deadline_s, short* revents) {
  pollfd p{fd, events, 0};
  const int r = wait_fds(&p, 1, deadline_s);
  if (revents) *revents = r > 0 ? p.revents : 0;
  return r > 0;
}

Wire* Clock::wire(const std::string&) {
  return nullptr;
}

Clock::Party* Clock::mine() const {
  return t_current && t_current->clock == this ? t_current : nullptr;
}

void Clock::set_current(Party* p) {
  t_current = p;
}

// ---------------------------------------------------------------- WallClock

WallClock::WallClock(double scale) : start_(steady::now()), scale_(scale) {
  if (!(scale >= 1e-3)) throw std::invalid_argument("clock scale must be >= 0.001");
}

double WallClock::now_s() const {
  return seconds_between(start_, steady::now()) * scale_;
}

steady::time_point WallClock::wall_at(double t_s) const {
  if (!std::isfinite(t_s)) return steady::time_point::max();
  return start_ + std::chrono::duration_cast<steady::duration>(
                      std::chrono::duration<double>(std::max(0.0, t_s) / scale_));
}

void WallClock::sleep_until_s(double t_s) {
  Party* p = mine();
  const auto target = wall_at(t_s);
  while (steady::now() < target) {
    if (p && p->wall_interrupt.exchange(false)) return;
    std::this_thread::sleep_until(std::min(target, steady::now() + kSlice));
  }
}

int WallClock::wait_fds(pollfd* fds, size_t n, double deadline_s) {
  Party* p = mine();
  const auto target = wall_at(deadline_s);
  for (;;) {
    const int timeout = target == steady::time_point::max() ? kSliceMs : poll_ms_until(target);
    const int r = ::poll(fds, n, timeout);
    if (r != 0) return r;
    if (steady::now() >= target) return 0;
    if (p && p->wall_interrupt.exchange(false)) return 0;
  }
}

std::shared_ptr<Clock::Party> WallClock::join(std::string name) {
  auto p = std::make_shared<Party>();
  p->clock = this;
  p->name = std::move(name);
  return p;
}

void WallClock::leave(Party&) {}

void WallClock::interrupt(Party& p) {
  p.wall_interrupt = true;
}

bool WallClock::wait_condition(Condition& c, std::unique_lock<std::mutex>& lock,
                               double deadline_s) {
  Party* p = mine();
  const auto target = wall_at(deadline_s);
  if (p && p->wall_interrupt.exchange(false)) return steady::now() < target;
  c.cv_.wait_until(lock, std::min(target, steady::now() + kSlice));
  return steady::now() < target;
}

void WallClock::notify_condition(Condition& c) {
  c.cv_.notify_all();
}

void WallClock::timer_add(Timer& t) {
  t.thread_ = std::thread([this, &t] {
    std::unique_lock<std::mutex> lk(t.m_);
    while (!t.stop_) {
      if (t.armed_s_ <= now_s()) {
        t.armed_s_ = kNever;
        lk.unlock();
        t.fn_();
        lk.lock();
        continue;
      }
      const auto target = wall_at(t.armed_s_);
      if (target == steady::time_point::max())
        t.cv_.wait(lk);
      else
        t.cv_.wait_until(lk, target);
    }
  });
}

void WallClock::timer_arm(Timer& t, double t_s) {
  {
    std::lock_guard<std::mutex> g(t.m_);
    t.armed_s_ = t_s;
  }
  t.cv_.notify_all();
}

void WallClock::timer_remove(Timer& t) {
  {
    std::lock_guard<std::mutex> g(t.m_);
    t.stop_ = true;
  }
  t.cv_.notify_all();
  if (t.thread_.joinable()) t.thread_.join();
}

// ---------------------------------------------------------------- LockstepClock

LockstepClock::LockstepClock() : LockstepClock(Options{}) {}

LockstepClock::LockstepClock(Options options) : opt_(std::move(options)), wall0_(steady::now()) {
  guard_ = std::thread([this] { guard_loop(); });
}

LockstepClock::~LockstepClock() {
  {
    std::lock_guard<std::mutex> g(m_);
    stop_guard_ = true;
  }
  guard_cv_.notify_all();
  guard_.join();
}

double LockstepClock::wall_now_s() const {
  return broken_at_s_ + seconds_between(broken_wall_, steady::now());
}

double LockstepClock::now_s() const {
  if (broken_.load(std::memory_order_acquire)) return wall_now_s();
  return now_.load(std::memory_order_acquire);
}

Wire* LockstepClock::wire(const std::string& name) {
  std::lock_guard<std::mutex> g(m_);
  auto& w = wires_[name];
  if (!w) w = std::make_unique<Wire>(name);
  return w.get();
}

std::shared_ptr<Clock::Party> LockstepClock::join(std::string name) {
  auto p = std::make_shared<Party>();
  p->clock = this;
  p->name = std::move(name);
  p->efd = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (p->efd < 0) throw Error("lockstep clock: eventfd failed");
  std::lock_guard<std::mutex> g(m_);
  p->order = next_order_++;
  parties_.push_back(p.get());
  become_locked(*p, State::kRunning);
  return p;
}

void LockstepClock::leave(Party& p) {
  std::unique_lock<std::mutex> lk(m_);
  if (p.state == State::kLeft) return;
  become_locked(p, State::kLeft);
  if (p.cond) std::erase(p.cond->waiters_, &p);
  p.cond = nullptr;
  std::erase(parties_, &p);
  ++wakes_;
  schedule_locked(lk);
}

void LockstepClock::interrupt(Party& p) {
  std::lock_guard<std::mutex> g(m_);
  if (p.state == State::kLeft) return;
  if (p.waiting() && !broken_)
    wake_locked(p);
  else
    p.interrupted = true;
  if (broken_) {
    p.cv.notify_all();
    time_cv_.notify_all();
  }
}

void LockstepClock::timer_add(Timer& t) {
  auto p = std::make_shared<Party>();
  p->clock = this;
  p->name = t.name_;
  p->kind = kTimer;
  p->timer = &t;
  std::lock_guard<std::mutex> g(m_);
  become_locked(*p, State::kWaiting);  // a timer holds time only while its fn runs
  p->order = next_order_++;
  parties_.push_back(p.get());
  t.party_ = std::move(p);
}

void LockstepClock::timer_arm(Timer& t, double t_s) {
  std::unique_lock<std::mutex> lk(m_);
  t.party_->deadline = t_s;
  schedule_locked(lk);  // only does something when every participant waits
}

void LockstepClock::timer_remove(Timer& t) {
  std::unique_lock<std::mutex> lk(m_);
  Party& p = *t.party_;
  p.deadline = kNever;
  time_cv_.wait(lk, [&] { return p.state != State::kFiring; });
  std::erase(parties_, &p);
  become_locked(p, State::kLeft);
}

void LockstepClock::become_locked(Party& p, State to) {
  if (!may_become(p.state, to)) {
    std::fprintf(stderr, "lockstep clock: %s cannot go from state %d to %d\n", p.name.c_str(),
                 static_cast<int>(p.state), static_cast<int>(to));
    std::abort();
  }
  if (holds_time(p.state)) --busy_;
  if (holds_time(to)) ++busy_;
  p.state = to;
}

void LockstepClock::wake_locked(Party& p) {
  become_locked(p, State::kRunning);
  p.woken = true;
  p.deadline = kNever;
  ++wakes_;
  if (p.cond) {
    std::erase(p.cond->waiters_, &p);
    p.cond = nullptr;
  }
  if (p.kind == kFds) {
    const uint64_t one = 1;
    [[maybe_unused]] const ssize_t w = ::write(p.efd, &one, sizeof one);
  } else {
    p.cv.notify_one();
  }
}

void LockstepClock::busy_again_locked(Party& p) {
  // Woken by its own descriptor (or the clock broke): running again without the clock's say.
  if (p.waiting()) {
    become_locked(p, State::kRunning);
    p.deadline = kNever;
    if (p.cond) {
      std::erase(p.cond->waiters_, &p);
      p.cond = nullptr;
    }
  }
  ++wakes_;
}

void LockstepClock::idle_locked(Party& p, double deadline_s, int kind,
                                std::unique_lock<std::mutex>& lk) {
  p.deadline = deadline_s;
  p.kind = kind;
  become_locked(p, State::kWaiting);
  p.woken = false;
  p.notified = false;
  schedule_locked(lk);
}

void LockstepClock::schedule_locked(std::unique_lock<std::mutex>& lk) {
  for (;;) {
    if (busy_ > 0 || pacing_ || broken_) return;
    bool unread = false, only_device_output = true;
    for (const auto& [name, w] : wires_)
      if (w->pending()) unread = true, only_device_output &= w->device_output();
    // A reader has not read what was sent at this instant yet: nothing moves on, but where only
    // devices' outputs wait, the other devices' timers of this same instant may run meanwhile (so
    // eight units' samples of one instant travel their ptys together, not one after the other).
    if (unread && !only_device_output) return;
    // The earliest deadline; among equal ones the first to have joined (a fixed order).
    Party* next = nullptr;
    for (Party* p : parties_)
      if (p->waiting() && (!unread || (p->timer && p->deadline <= now_.load())) &&
          p->deadline < (next ? next->deadline : kNever))
        next = p;
    if (!next) return;  // every one waits for something only another can send: the guard reports
    const double t = next->deadline;
    if (t > now_.load()) {
      if (opt_.pace > 0) {
        const auto target = wall0_ + std::chrono::duration_cast<steady::duration>(
                                         std::chrono::duration<double>(t / opt_.pace));
        if (steady::now() < target) {
          pacing_ = true;
          time_cv_.wait_until(lk, target);
          pacing_ = false;
          continue;  // the world may have moved meanwhile
        }
      }
      now_.store(t, std::memory_order_release);
      time_cv_.notify_all();
    }
    if (next->timer) {
      // Runs here, in this thread, outside the lock; counted as running meanwhile.
      become_locked(*next, State::kFiring);
      next->deadline = kNever;
      ++wakes_;
      Timer* timer = next->timer;
      lk.unlock();
      timer->fn_();
      lk.lock();
      become_locked(*next, State::kWaiting);
      time_cv_.notify_all();  // timer_remove may wait for this run
      continue;
    }
    wake_locked(*next);
    return;
  }
}

void LockstepClock::sleep_until_s(double t_s) {
  Party* p = mine();
  std::unique_lock<std::mutex> lk(m_);
  if (!p) {  // not a participant: wait passively for time to come
    time_cv_.wait(lk, [&] { return broken_ || now_.load() >= t_s; });
  } else if (!broken_) {
    if (p->interrupted) {
      p->interrupted = false;
      return;
    }
    if (t_s <= now_.load()) return;
    idle_locked(*p, t_s, kSleep, lk);
    p->cv.wait(lk, [&] { return p->woken || broken_.load(); });
    const bool woken = p->woken;
    if (!woken) busy_again_locked(*p);
    p->woken = false;
    if (woken) return;
  }
  // Broken: wall time from where the clock stood.
  while (now_s() < t_s && !(p && p->interrupted)) {
    lk.unlock();
    std::this_thread::sleep_for(std::min<steady::duration>(
        kSlice, std::chrono::duration_cast<steady::duration>(
                    std::chrono::duration<double>(std::max(0.0, t_s - now_s())))));
    lk.lock();
  }
  if (p) p->interrupted = false;
}

int LockstepClock::wait_fds(pollfd* fds, size_t n, double deadline_s) {
  if (n > 0) {
    const int r = ::poll(fds, n, 0);  // ready already: no need to wait at all
    if (r != 0) return r;
  }
  Party* p = mine();
  if (p && !broken_) {
    {
      std::unique_lock<std::mutex> lk(m_);
      if (p->interrupted) {
        p->interrupted = false;
        return 0;
      }
      if (deadline_s <= now_.load()) return 0;
      idle_locked(*p, deadline_s, kFds, lk);
    }
    std::vector<pollfd> all(fds, fds + n);
    all.push_back({p->efd, POLLIN, 0});
    int r;
    do {
      r = ::poll(all.data(), all.size(), 200);  // 200 ms slices only to notice a broken clock
    } while (r == 0 && !broken_);
    const int err = errno;
    {
      std::lock_guard<std::mutex> g(m_);
      if (!p->woken) busy_again_locked(*p);
      p->woken = false;
    }
    uint64_t v;
    [[maybe_unused]] const ssize_t rd = ::read(p->efd, &v, sizeof v);
    if (r < 0) {
      errno = err;
      return -1;
    }
    int count = 0;
    for (size_t i = 0; i < n; ++i) {
      fds[i].revents = all[i].revents;
      if (all[i].revents) ++count;
    }
    return count;
  }
  // Not a participant, or the clock broke: poll in short wall slices against the clock's time.
  for (;;) {
    const int r = ::poll(fds, n, 1);
    if (r != 0) return r;
    if (now_s() >= deadline_s) return 0;
    if (p) {
      std::lock_guard<std::mutex> g(m_);
      if (p->interrupted) {
        p->interrupted = false;
        return 0;
      }
    }
  }
}

bool LockstepClock::wait_condition(Condition& c, std::unique_lock<std::mutex>& lock,
                                   double deadline_s) {
  Party* p = mine();
  if (p && !broken_) {
    std::unique_lock<std::mutex> lk(m_);  // lock order: the caller's lock, then the clock's
    if (p->interrupted) {
      p->interrupted = false;
      return now_.load() < deadline_s;
    }
    if (deadline_s <= now_.load()) return false;
    c.waiters_.push_back(p);
    p->cond = &c;
    lock.unlock();  // registered first: a notify from here on reaches this waiter
    idle_locked(*p, deadline_s, kCondition, lk);
    p->cv.wait(lk, [&] { return p->woken || broken_.load(); });
    if (!p->woken) busy_again_locked(*p);
    p->woken = false;
    const bool notified = p->notified;
    p->notified = false;
    lk.unlock();
    lock.lock();
    return notified || now_s() < deadline_s;
  }
  // Not a participant, or broken: short wall slices.
  c.cv_.wait_for(lock, std::chrono::milliseconds(p ? 20 : 1));
  if (p) {
    std::lock_guard<std::mutex> g(m_);
    p->interrupted = false;
  }
  return now_s() < deadline_s;
}

void LockstepClock::notify_condition(Condition& c) {
  {
    std::lock_guard<std::mutex> g(m_);
    ++c.generation_;
    const std::vector<Party*> waiting = c.waiters_;
    for (Party* p : waiting) {
      p->notified = true;
      wake_locked(*p);
    }
    c.waiters_.clear();
  }
  c.cv_.notify_all();
}

std::string LockstepClock::describe_locked() const {
  std::string s;
  char b[96];
  for (const Party* p : parties_) {
    if (!s.empty()) s += "; ";
    s += p->name + ": ";
    if (!p->waiting()) {
      s += p->state == State::kFiring ? "firing" : "running";
      continue;
    }
    if (p->kind == kTimer && !std::isfinite(p->deadline)) {
      s += "not armed";
      continue;
    }
    s += p->kind == kFds         ? "waiting for input"
         : p->kind == kCondition ? "waiting for an event"
         : p->kind == kTimer     ? "armed"
                                 : "sleeping";
    if (std::isfinite(p->deadline)) {
      std::snprintf(b, sizeof b, " until %.6f s", p->deadline);
      s += b;
    } else {
      s += " with no deadline";
    }
  }
  for (const auto& [name, w] : wires_)
    if (const uint64_t n = w->pending()) s += "; " + name + ": " + std::to_string(n) + " unread";
  return s;
}

std::string LockstepClock::describe() const {
  std::lock_guard<std::mutex> g(m_);
  return describe_locked();
}

std::string LockstepClock::stall() const {
  std::lock_guard<std::mutex> g(m_);
  return stall_;
}

void LockstepClock::break_locked(const std::string& why) {
  stall_ = why;
  broken_at_s_ = now_.load();
  broken_wall_ = steady::now();
  broken_.store(true, std::memory_order_release);
  for (Party* p : parties_) {
    p->cv.notify_all();
    const uint64_t one = 1;
    [[maybe_unused]] const ssize_t w = ::write(p->efd, &one, sizeof one);
  }
  time_cv_.notify_all();
}

void LockstepClock::guard_loop() {
  std::unique_lock<std::mutex> lk(m_);
  uint64_t last_wakes = wakes_.load();
  auto last_change = steady::now();
  while (!stop_guard_) {
    guard_cv_.wait_for(lk, std::chrono::milliseconds(200));
    if (stop_guard_ || broken_) continue;
    const auto now = steady::now();
    if (wakes_.load() != last_wakes || pacing_ || parties_.empty()) {
      last_wakes = wakes_.load();
      last_change = now;
      continue;
    }
    const double quiet_s = seconds_between(last_change, now);
    const bool all_wait = busy_ == 0;  // everyone waits, yet nobody can be woken
    if (!(all_wait ? quiet_s > opt_.deadlock_wall_s : quiet_s > opt_.guard_wall_s)) continue;
    char b[160];
    std::snprintf(b, sizeof b,
                  "lockstep clock stalled at %.6f s of simulated time for %.0f s of wall time "
                  "(%s): ",
                  now_.load(), quiet_s,
                  all_wait ? "every participant waits for another" : "a participant never yields");
    break_locked(b + describe_locked());
    const auto on_stall = opt_.on_stall;
    const std::string msg = stall_;
    lk.unlock();
    if (on_stall) on_stall(msg);
    lk.lock();
  }
}

// ---------------------------------------------------------------- Timer

Timer::Timer(Clock& clock, std::string name, std::function<void()> fn)
    : clock_(clock), name_(std::move(name)), fn_(std::move(fn)) {
  clock_.timer_add(*this);
}

Timer::~Timer() {
  clock_.timer_remove(*this);
}

void Timer::arm(double t_s) {
  clock_.timer_arm(*this, t_s);
}

// ---------------------------------------------------------------- Thread, Member

Thread::Thread(Clock& clock, std::string name, std::function<void()> body)
    : clock_(&clock), party_(clock.join(std::move(name))) {
  thread_ = std::thread([c = clock_, party = party_, body = std::move(body)] {
    Clock::set_current(party.get());
    struct Leave {
      Clock* c;
      Clock::Party* p;
      ~Leave() {
        c->leave(*p);
        Clock::set_current(nullptr);
      }
    } leave{c, party.get()};
    body();
  });
}

Thread::Thread(Thread&& o) noexcept
    : clock_(o.clock_), party_(std::move(o.party_)), thread_(std::move(o.thread_)) {}

Thread& Thread::operator=(Thread&& o) noexcept {
  if (this != &o) {
    join();
    clock_ = o.clock_;
    party_ = std::move(o.party_);
    thread_ = std::move(o.thread_);
  }
  return *this;
}

Thread::~Thread() {
  join();
}

void Thread::interrupt() {
  if (party_ && clock_) clock_->interrupt(*party_);
}

void Thread::join() {
  if (!thread_.joinable()) return;
  interrupt();
  thread_.join();
}

Member::Member(Clock& clock, std::string name)
    : clock_(clock), party_(clock.join(std::move(name))), previous_(t_current) {
  Clock::set_current(party_.get());
}

Member::~Member() {
  clock_.leave(*party_);
  Clock::set_current(previous_);
}

}  // namespace hilbench::core
