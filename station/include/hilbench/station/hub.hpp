#pragma once
// The station view's picture of the bench: a run observer that keeps the state a page needs
// (what runs, its step, the samples, the measurements, the verdict) and turns the run's events into
// a numbered stream of server-sent events. One Hub per station; any number of viewers read it.
#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilbench/bench/events.hpp"

namespace hilbench::analysis {
class ReferenceField;
}

namespace hilbench::station {

/// One server-sent event: its number, its type (the SSE `event:` field) and its JSON data.
struct Event {
  uint64_t seq = 0;
  std::string type;
  std::string data;
};

class Hub final : public bench::RunObserver {
 public:
  /// `station`: the ID shown on the page; `mode`: "simulated" or "hardware".
  Hub(std::string station, std::string mode);
  ~Hub() override;

  /// A run starts (state running): the last run's picture is cleared.
  void begin_run(const std::string& unit, const std::string& profile, const std::string& run_id);
  /// The run is over and its report drawn (or not): state done, the banner stays until the next.
  void end_run(core::Outcome outcome, const std::string& reason, const std::string& report_url);
  /// A line for the page's log (also the run's own news).
  void note(const std::string& text);

  /// Hardware: asks the controlling browser to confirm motion; waits for answer() or cancel().
  bool ask_confirmation(const std::string& question, std::chrono::seconds timeout);
  void answer(bool yes);

  /// GET /api/status: {state, unit, profile, run, verdict (null while running), reason, report}.
  nlohmann::json status() const;
  /// Everything a page that has just connected needs (the status, the step, the cloud so far, the
  /// measurements), as one `snapshot` event, and the number of the last event it includes.
  Event snapshot() const;
  /// Events after `after`, waiting up to `timeout` for one. nullopt: `after` is older than the
  /// events still kept (the viewer takes a new snapshot).
  std::optional<std::vector<Event>> events_after(uint64_t after, std::chrono::milliseconds timeout);
  /// Emits a `live` event with what arrived since the last one (table angles, samples); the
  /// server calls this every 25 ms.
  void flush_live();
  /// Wakes every viewer waiting in events_after (the server is stopping).
  void wake_all();

  // The run's events (bench::RunObserver).
  void on_stage(const std::string& stage) override;
  void on_line(const std::string& text) override;
  void on_step(size_t index, size_t count, const std::string& label, double t_s,
               double total_s) override;
  void on_unit_identified(size_t slot, const std::string& serial, const std::string& port) override;
  void on_samples(const std::string& unit, size_t samples, uint64_t dropped_bytes) override;
  void on_table(double t_s, const std::array<double, 3>& pos_deg) override;
  void on_mag(const std::string& unit, const std::vector<sensors::MagSample>& got) override;
  void on_gnss(const std::vector<sensors::GnssFix>& got) override;
  void on_unit_failed(const std::string& unit, const std::string& why) override;
  void on_measurement(const std::string& unit, const nlohmann::json& m) override;
  void on_unit_verdict(const std::string& unit, core::Outcome verdict,
                       const std::string& reason) override;

 private:
  struct Point {
    double t_s;
    float x, y, z;  // gauss, as the unit sent them
  };
  struct Sensor {
    std::vector<Point> points;  // the run's samples (the snapshot sends a strided subset)
    size_t sent_to_live = 0;    // points already in a live event
    size_t samples = 0;
    uint64_t dropped_bytes = 0;
    std::string failure;
  };
  /// What the page shows of the current (or last) run; a new run starts from a fresh one.
  struct Picture {
    std::string state = "idle", unit, profile, run_id, verdict, reason, report_url, stage;
    nlohmann::json step;  // the last step event's data
    nlohmann::json measurements = nlohmann::json::array();
    nlohmann::json units = nlohmann::json::array();  // slot, serial, port, verdict, reason
    std::map<std::string, Sensor> sensors;
    nlohmann::json gnss;  // fixes, valid, sats, lat/lon of the last
    bool gnss_new = false;
    std::array<double, 3> table_deg{};
    double table_t_s = -1;
    bool table_new = false;
    // Wall-clock receipt (ms since the epoch) of the oldest and newest sample not yet in a live
    // event: the page measures its latency against them.
    double first_pending_rx_wall_ms = 0, last_pending_rx_wall_ms = 0;
    bench::WallPace pace;
  };
  void push(const std::string& type, const nlohmann::json& data);  // m_ held
  nlohmann::json status_locked() const;

  mutable std::mutex m_;
  std::condition_variable cv_;
  const std::string station_, mode_;
  Picture run_;
  std::deque<Event> events_;  // the last kKeep
  uint64_t seq_ = 0;
  std::optional<std::string> question_;
  std::optional<bool> answer_;
  std::condition_variable answer_cv_;
  // The WMM, loaded once at the start: the page's expected-field sphere from the first fix.
  std::unique_ptr<analysis::ReferenceField> wmm_;
};

}  // namespace hilbench::station
