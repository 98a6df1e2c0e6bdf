#include "hilbench/station/hub.hpp"

#include <algorithm>
#include <cmath>
#include <ctime>

#include "hilbench/analysis/field.hpp"
#include "hilbench/app/paths.hpp"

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
// One line of JSON; bytes that are not UTF-8 (a garbled serial) become U+FFFD, never an exception.
std::string text_of(const nlohmann::json& j) {
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}
}  // namespace

Hub::Hub(std::string station, std::string mode)
    : station_(std::move(station)), mode_(std::move(mode)) {
  try {
    wmm_ = std::make_unique<analysis::ReferenceField>(app::magnetic_dir());
  } catch (const std::exception&) {  // the page then draws no expected-field sphere
  }
}

Hub::~Hub() = default;

void Hub::push(const std::string& type, const nlohmann::json& data) {
  events_.push_back({++seq_, type, text_of(data)});
  if (events_.size() > kKeep) events_.pop_front();
  cv_.notify_all();
}

void Hub::begin_run(const std::string& unit, const std::string& profile,
                    const std::string& run_id) {
  std::lock_guard<std::mutex> g(m_);
  run_ = Picture{};
  run_.state = "running";
  run_.unit = unit;
  run_.profile = profile;
  run_.run_id = run_id;
  question_.reset();
  push("run", status_locked());
}

void Hub::end_run(core::Outcome outcome, const std::string& reason, const std::string& report_url) {
  std::lock_guard<std::mutex> g(m_);
  run_.state = "done";
  run_.verdict = core::to_string(outcome);
  run_.reason = reason;
  run_.report_url = report_url;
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
  const Picture& r = run_;
  return {{"station", station_},
          {"mode", mode_},
          {"state", r.state},
          {"unit", r.unit},
          {"profile", r.profile},
          {"run", r.run_id},
          {"verdict", r.state == "done" ? nlohmann::json(r.verdict) : nlohmann::json()},
          {"reason", r.reason},
          {"report", r.report_url.empty() ? nlohmann::json() : nlohmann::json(r.report_url)},
          {"stage", r.stage}};
}

nlohmann::json Hub::status() const {
  std::lock_guard<std::mutex> g(m_);
  return status_locked();
}

Event Hub::snapshot() const {
  std::lock_guard<std::mutex> g(m_);
  nlohmann::json d = {{"status", status_locked()},
                      {"step", run_.step},
                      {"measurements", run_.measurements},
                      {"units", run_.units},
                      {"question", question_ ? nlohmann::json(*question_) : nlohmann::json()},
                      {"gnss", run_.gnss}};
  if (run_.table_t_s >= 0) d["table"] = {{"t_s", run_.table_t_s}, {"deg", run_.table_deg}};
  nlohmann::json sensors = nlohmann::json::object();
  for (const auto& [unit, s] : run_.sensors) {
    const size_t stride = std::max<size_t>(1, s.points.size() / kSnapshotPoints + 1);
    sensors[unit] = {{"points", points_json(s.points, 0, stride)},
                     {"samples", s.samples},
                     {"dropped_bytes", s.dropped_bytes},
                     {"failure", s.failure}};
  }
  d["sensors"] = std::move(sensors);
  return {seq_, "snapshot", text_of(d)};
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
  if (run_.table_new) {
    d["table"] = {{"t_s", run_.table_t_s}, {"deg", run_.table_deg}};
    run_.table_new = false;
    any = true;
  }
  nlohmann::json sensors = nlohmann::json::object();
  for (auto& [unit, s] : run_.sensors) {
    if (s.sent_to_live == s.points.size()) continue;
    sensors[unit] = {{"points", points_json(s.points, s.sent_to_live, 1)},
                     {"samples", s.samples},
                     {"dropped_bytes", s.dropped_bytes}};
    s.sent_to_live = s.points.size();
    any = true;
  }
  if (run_.gnss_new) {
    d["gnss"] = run_.gnss;
    run_.gnss_new = false;
    any = true;
  }
  if (!any) return;
  if (!sensors.empty()) {
    d["sensors"] = std::move(sensors);
    d["rx_first_wall_ms"] = run_.first_pending_rx_wall_ms;
    d["rx_last_wall_ms"] = run_.last_pending_rx_wall_ms;
    run_.first_pending_rx_wall_ms = 0;
  }
  push("live", d);
}

void Hub::on_stage(const std::string& stage) {
  std::lock_guard<std::mutex> g(m_);
  run_.stage = stage;
  push("stage", {{"stage", stage}});
}

void Hub::on_line(const std::string& text) {
  note(text);
}

void Hub::on_step(size_t index, size_t count, const std::string& label, double t_s,
                  double total_s) {
  std::lock_guard<std::mutex> g(m_);
  const double left_s = run_.pace.left_s(t_s, total_s);
  const nlohmann::json left = left_s >= 0 ? nlohmann::json(std::round(left_s)) : nlohmann::json();
  run_.step = {{"index", index}, {"count", count},     {"label", label},
               {"t_s", t_s},     {"total_s", total_s}, {"left_wall_s", left}};
  push("step", run_.step);
}

void Hub::on_unit_identified(size_t slot, const std::string& serial, const std::string& port) {
  std::lock_guard<std::mutex> g(m_);
  nlohmann::json u = {
      {"slot", slot}, {"serial", serial}, {"port", port}, {"verdict", nullptr}, {"reason", ""}};
  run_.units.push_back(u);
  push("unit", u);
}

void Hub::on_samples(const std::string& unit, size_t samples, uint64_t dropped_bytes) {
  std::lock_guard<std::mutex> g(m_);
  auto& s = run_.sensors[unit];
  s.samples = std::max(s.samples, samples);
  s.dropped_bytes = dropped_bytes;
}

void Hub::on_table(double t_s, const std::array<double, 3>& pos_deg) {
  std::lock_guard<std::mutex> g(m_);
  run_.table_t_s = t_s;
  run_.table_deg = pos_deg;
  run_.table_new = true;
}

void Hub::on_mag(const std::string& unit, const std::vector<sensors::MagSample>& got) {
  std::lock_guard<std::mutex> g(m_);
  auto& s = run_.sensors[unit];
  for (const auto& m : got)
    s.points.push_back({m.t_rx_s, static_cast<float>(m.field_gauss[0]),
                        static_cast<float>(m.field_gauss[1]),
                        static_cast<float>(m.field_gauss[2])});
  s.samples = s.points.size();
  run_.last_pending_rx_wall_ms = wall_ms();
  if (run_.first_pending_rx_wall_ms == 0)
    run_.first_pending_rx_wall_ms = run_.last_pending_rx_wall_ms;
}

void Hub::on_gnss(const std::vector<sensors::GnssFix>& got) {
  std::lock_guard<std::mutex> g(m_);
  if (run_.gnss.is_null())
    run_.gnss = {{"fixes", 0}, {"valid", 0}, {"t0_s", got.empty() ? 0.0 : got[0].t_s}};
  run_.gnss["fixes"] = run_.gnss["fixes"].get<size_t>() + got.size();
  for (const auto& f : got) {
    if (!f.valid()) continue;
    run_.gnss["valid"] = run_.gnss["valid"].get<size_t>() + 1;
    run_.gnss["sats"] = f.num_sats;
    run_.gnss["lat_deg"] = f.lat_deg;
    run_.gnss["lon_deg"] = f.lon_deg;
    // The field the calibrated samples should have, from the first fix's site (WMM, the date of
    // the fix, else today's): the sphere the page draws. The run's analysis computes its own.
    if (wmm_ && !run_.gnss.contains("field_gauss") && std::isfinite(f.alt_hae_m())) try {
        std::string date = f.time_utc.size() >= 10 && f.time_utc[4] == '-'
                               ? f.time_utc.substr(0, 10)
                               : std::string();
        if (date.empty()) {
          char b[16];
          const std::time_t now = std::time(nullptr);
          std::tm tm{};
          gmtime_r(&now, &tm);
          std::strftime(b, sizeof b, "%Y-%m-%d", &tm);
          date = b;
        }
        const auto fld =
            wmm_->at(f.lat_deg, f.lon_deg, f.alt_hae_m(), analysis::fractional_year(date));
        run_.gnss["field_gauss"] = fld.total_nT() * 1e-5;
      } catch (const std::exception&) {  // outside the model's years: no sphere
      }
  }
  if (!got.empty()) run_.gnss["t_s"] = got.back().t_s;
  run_.gnss_new = true;
}

void Hub::on_unit_failed(const std::string& unit, const std::string& why) {
  std::lock_guard<std::mutex> g(m_);
  run_.sensors[unit].failure = why;
  push("unit_failed", {{"unit", unit}, {"why", why}});
}

void Hub::on_measurement(const std::string& unit, const nlohmann::json& m) {
  std::lock_guard<std::mutex> g(m_);
  nlohmann::json e = m;
  e["serial"] = unit;  // "unit" is the measurement's own (%, gauss)
  run_.measurements.push_back(e);
  push("measurement", e);
}

void Hub::on_unit_verdict(const std::string& unit, core::Outcome outcome,
                          const std::string& reason) {
  const std::string verdict = core::to_string(outcome);
  std::lock_guard<std::mutex> g(m_);
  for (auto& u : run_.units)
    if (u["serial"] == unit) u["verdict"] = verdict, u["reason"] = reason;
  push("unit_verdict", {{"unit", unit}, {"verdict", verdict}, {"reason", reason}});
}

}  // namespace hilbench::station
