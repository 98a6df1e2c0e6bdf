#include "hilbench/station/hub.hpp"

#include <algorithm>
#include <cmath>

namespace hilbench::station {

namespace {
constexpr size_t kKeep = 4000;  // events kept for viewers that fall behind (~3 min of live)
constexpr size_t kSnapshotPoints = 4000;  // a unit's cloud in a snapshot, strided

double wall_ms() {
  using namespace std::chrono;
  return static_cast<double>(
             duration_cast<microseconds>(system_clock::now().time_since_epoch()).count()) /
         1000.0;
}

template <typename P>
nlohmann::json points_json(const std::vector<P>& pts, size_t from, size_t stride) {
  // [t_s, x, y, z] rows, rounded to what the sensor resolves (HMR2300R: 67 uG) to keep events
  // small.
  nlohmann::json a = nlohmann::json::array();
  for (size_t i = from; i < pts.size(); i += stride) {
    const auto& p = pts[i];
    const auto g = [](float v) { return std::round(static_cast<double>(v) * 1e5) / 1e5; };
    a.push_back({std::round(p.t_s * 1000) / 1000, g(p.x), g(p.y), g(p.z)});
  }
  return a;
}
}  // namespace

Hub::Hub(std::string station, std::string mode)
    : station_(std::move(station)), mode_(std::move(mode)) {}

void Hub::push(const std::string& type, const nlohmann::json& data) {
  events_.push_back(
      {++seq_, type, data.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace)});
  if (events_.size() > kKeep) events_.pop_front();
  cv_.notify_all();
}

void Hub::begin_run(const std::string& unit, const std::string& profile,
                    const std::string& run_id) {
  std::lock_guard<std::mutex> g(m_);
  state_ = "running";
  unit_ = unit;
  profile_ = profile;
  run_id_ = run_id;
  verdict_.clear();
  reason_.clear();
  report_url_.clear();
  stage_.clear();
  step_ = nullptr;
  measurements_ = nlohmann::json::array();
  unit_verdicts_ = nlohmann::json::object();
  sensors_.clear();
  gnss_ = nullptr;
  gnss_new_ = false;
  table_t_s_ = -1;
  t0_s_ = -1;
  question_.reset();
  push("run", status_locked());
}

void Hub::end_run(const std::string& outcome, const std::string& reason,
                  const std::string& report_url) {
  std::lock_guard<std::mutex> g(m_);
  state_ = "done";
  verdict_ = outcome;
  reason_ = reason;
  report_url_ = report_url;
  push("verdict", status_locked());
}

void Hub::note(const std::string& text) {
  std::lock_guard<std::mutex> g(m_);
  push("line", {{"text", text}});
}

bool Hub::ask_confirmation(const std::string& question, std::chrono::seconds timeout) {
  std::unique_lock<std::mutex> lk(m_);
  question_ = question;
  answer_.reset();
  push("confirm", {{"question", question}});
  const bool got = answer_cv_.wait_for(lk, timeout, [&] { return answer_.has_value(); });
  question_.reset();
  push("confirm", {{"question", nullptr}});
  return got && *answer_;
}

void Hub::answer(bool yes) {
  std::lock_guard<std::mutex> g(m_);
  if (!question_) return;
  answer_ = yes;
  answer_cv_.notify_all();
}

nlohmann::json Hub::status_locked() const {
  nlohmann::json s = {
      {"station", station_},
      {"mode", mode_},
      {"state", state_},
      {"unit", unit_},
      {"profile", profile_},
      {"run", run_id_},
      {"verdict", nullptr},
      {"reason", reason_},
      {"report", report_url_.empty() ? nlohmann::json() : nlohmann::json(report_url_)},
      {"stage", stage_}};
  if (state_ == "done") s["verdict"] = verdict_;
  return s;
}

nlohmann::json Hub::status() const {
  std::lock_guard<std::mutex> g(m_);
  return status_locked();
}

Event Hub::snapshot() const {
  std::lock_guard<std::mutex> g(m_);
  nlohmann::json d = {{"status", status_locked()},
                      {"step", step_},
                      {"measurements", measurements_},
                      {"unit_verdicts", unit_verdicts_},
                      {"question", question_ ? nlohmann::json(*question_) : nlohmann::json()}};
  if (table_t_s_ >= 0) d["table"] = {{"t_s", table_t_s_}, {"deg", table_deg_}};
  nlohmann::json sensors = nlohmann::json::object();
  for (const auto& [unit, s] : sensors_) {
    const size_t stride = std::max<size_t>(1, s.points.size() / kSnapshotPoints + 1);
    sensors[unit] = {{"points", points_json(s.points, 0, stride)},
                     {"samples", s.samples},
                     {"dropped_bytes", s.dropped_bytes},
                     {"failure", s.failure}};
  }
  d["sensors"] = std::move(sensors);
  d["gnss"] = gnss_;
  return {seq_, "snapshot", d.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace)};
}

std::optional<std::vector<Event>> Hub::events_after(uint64_t after,
                                                    std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lk(m_);
  cv_.wait_for(lk, timeout, [&] { return seq_ > after; });
  if (seq_ <= after) return std::vector<Event>{};
  if (events_.empty() || events_.front().seq > after + 1) return std::nullopt;
  std::vector<Event> out;
  for (auto it = events_.rbegin(); it != events_.rend() && it->seq > after; ++it)
    out.push_back(*it);
  std::reverse(out.begin(), out.end());
  return out;
}

void Hub::wake_all() {
  std::lock_guard<std::mutex> g(m_);
  cv_.notify_all();
  answer_cv_.notify_all();
}

void Hub::flush_live() {
  std::lock_guard<std::mutex> g(m_);
  nlohmann::json d = nlohmann::json::object();
  bool any = false;
  if (table_new_) {
    d["table"] = {{"t_s", table_t_s_}, {"deg", table_deg_}};
    table_new_ = false;
    any = true;
  }
  nlohmann::json sensors = nlohmann::json::object();
  for (auto& [unit, s] : sensors_) {
    if (s.sent_to_live == s.points.size()) continue;
    sensors[unit] = {{"points", points_json(s.points, s.sent_to_live, 1)},
                     {"samples", s.samples},
                     {"dropped_bytes", s.dropped_bytes}};
    s.sent_to_live = s.points.size();
    any = true;
  }
  if (gnss_new_) {
    d["gnss"] = gnss_;
    gnss_new_ = false;
    any = true;
  }
  if (!any) return;
  if (!sensors.empty()) {
    d["sensors"] = std::move(sensors);
    d["rx_first_wall_ms"] = first_pending_rx_wall_ms_;
    d["rx_last_wall_ms"] = last_pending_rx_wall_ms_;
    first_pending_rx_wall_ms_ = 0;
  }
  push("live", d);
}

void Hub::on_stage(const std::string& stage) {
  std::lock_guard<std::mutex> g(m_);
  stage_ = stage;
  push("stage", {{"stage", stage}});
}

void Hub::on_line(const std::string& text) {
  note(text);
}

void Hub::on_step(size_t index, size_t count, const std::string& label, double t_s,
                  double total_s) {
  std::lock_guard<std::mutex> g(m_);
  // Time left in wall seconds at the pace kept so far, as the terminal's progress line says it.
  const auto now = std::chrono::steady_clock::now();
  if (t0_s_ < 0) t0_s_ = t_s, wall0_ = now;
  const double wall_s = std::chrono::duration<double>(now - wall0_).count();
  nlohmann::json left = nullptr;
  if (t_s - t0_s_ > 0 && wall_s > 0.2)
    left = std::round(std::max(0.0, total_s - t_s) * wall_s / (t_s - t0_s_));
  step_ = {{"index", index}, {"count", count},     {"label", label},
           {"t_s", t_s},     {"total_s", total_s}, {"left_wall_s", left}};
  push("step", step_);
}

void Hub::on_samples(const std::string& unit, size_t samples, uint64_t dropped_bytes) {
  std::lock_guard<std::mutex> g(m_);
  auto& s = sensors_[unit];
  s.samples = std::max(s.samples, samples);
  s.dropped_bytes = dropped_bytes;
}

void Hub::on_table(double t_s, const std::array<double, 3>& pos_deg) {
  std::lock_guard<std::mutex> g(m_);
  table_t_s_ = t_s;
  table_deg_ = pos_deg;
  table_new_ = true;
}

void Hub::on_mag(const std::string& unit, const std::vector<sensors::MagSample>& got) {
  std::lock_guard<std::mutex> g(m_);
  auto& s = sensors_[unit];
  for (const auto& m : got)
    s.points.push_back({m.t_rx_s, static_cast<float>(m.field_gauss[0]),
                        static_cast<float>(m.field_gauss[1]),
                        static_cast<float>(m.field_gauss[2])});
  s.samples = s.points.size();
  last_pending_rx_wall_ms_ = wall_ms();
  if (first_pending_rx_wall_ms_ == 0) first_pending_rx_wall_ms_ = last_pending_rx_wall_ms_;
}

void Hub::on_gnss(const std::vector<sensors::GnssFix>& got) {
  std::lock_guard<std::mutex> g(m_);
  if (gnss_.is_null())
    gnss_ = {{"fixes", 0}, {"valid", 0}, {"t0_s", got.empty() ? 0.0 : got[0].t_s}};
  gnss_["fixes"] = gnss_["fixes"].get<size_t>() + got.size();
  for (const auto& f : got) {
    if (!f.valid()) continue;
    gnss_["valid"] = gnss_["valid"].get<size_t>() + 1;
    gnss_["sats"] = f.num_sats;
    gnss_["lat_deg"] = f.lat_deg;
    gnss_["lon_deg"] = f.lon_deg;
  }
  if (!got.empty()) gnss_["t_s"] = got.back().t_s;
  gnss_new_ = true;
}

void Hub::on_unit_failed(const std::string& unit, const std::string& why) {
  std::lock_guard<std::mutex> g(m_);
  sensors_[unit].failure = why;
  push("unit_failed", {{"unit", unit}, {"why", why}});
}

void Hub::on_measurement(const std::string& unit, const nlohmann::json& m) {
  std::lock_guard<std::mutex> g(m_);
  nlohmann::json e = m;
  e["serial"] = unit;  // "unit" is the measurement's own (%, gauss)
  measurements_.push_back(e);
  push("measurement", e);
}

void Hub::on_unit_verdict(const std::string& unit, const std::string& verdict,
                          const std::string& reason) {
  std::lock_guard<std::mutex> g(m_);
  unit_verdicts_[unit] = {{"verdict", verdict}, {"reason", reason}};
  push("unit_verdict", {{"unit", unit}, {"verdict", verdict}, {"reason", reason}});
}

}  // namespace hilbench::station
