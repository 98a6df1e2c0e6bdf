#include "hilbench/station/server.hpp"

#include <arpa/inet.h>
#include <httplib.h>
#include <netdb.h>
#include <poll.h>
#include <pthread.h>
#include <spdlog/logger.h>
#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <random>
#include <regex>

#include "hilbench/bench/names.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/progress.hpp"
#include "hilbench/bench/records.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/version.hpp"

namespace hilbench::station {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// The station's own log (RUNS/station.log): what it printed, who took control, every start, stop
// and confirmation, UTC-stamped; never the token.
std::shared_ptr<spdlog::logger>& station_log() {
  static std::shared_ptr<spdlog::logger> log;
  return log;
}

void open_station_log(const std::string& runs_dir) {
  try {
    fs::create_directories(runs_dir);
    auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(
        (fs::path(runs_dir) / "station.log").string(), false);
    auto log = std::make_shared<spdlog::logger>("station", std::move(sink));
    log->set_formatter(std::make_unique<spdlog::pattern_formatter>("%Y-%m-%dT%H:%M:%S.%eZ %-7l %v",
                                                                   spdlog::pattern_time_type::utc));
    log->flush_on(spdlog::level::info);
    station_log() = std::move(log);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hilbench: warning: no station.log in %s: %s\n", runs_dir.c_str(),
                 e.what());
  }
}

void note(spdlog::level::level_enum level, const std::string& text) {
  if (auto& log = station_log()) try {
      log->log(level, "{}", text);
    } catch (...) {  // a full disk loses log lines, never a run
    }
}

std::vector<ProfileChoice> profiles_in(const std::string& dir) {
  std::vector<ProfileChoice> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file() || e.path().extension() != ".yaml") continue;
    try {
      const auto p = bench::load_profile(e.path().string());
      ProfileChoice c{e.path().stem().string(),
                      fs::absolute(e.path()).string(),
                      p.name,
                      p.description,
                      p.nominal_duration_s(),
                      {}};
      const std::vector<double> step_s = p.step_durations_s();
      for (size_t k = 0; k < p.steps.size(); ++k)
        c.steps.push_back(
            {bench::step_kind_name(p.steps[k].kind), bench::step_label(p.steps[k]), step_s[k]});
      out.push_back(std::move(c));
    } catch (const std::exception& ex) {
      std::fprintf(stderr, "hilbench: station: profile skipped: %s\n", ex.what());
      note(spdlog::level::warn, std::string("profile skipped: ") + ex.what());
    }
  }
  if (ec) throw Error(dir + ": " + ec.message());
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
  return out;
}

namespace {

constexpr auto kLeaseUnattached = 10s;  // a claimed control no page's stream holds expires
// A thread per connection up to this many (each event stream holds one, a slow client one for at
// most kRequestDeadline): 64 slow-loris connections leave room for Stop.
constexpr int kThreads = 128;
constexpr int kMaxViewers = 24;
constexpr int kMaxPerClient = 32;      // connections from one address, the controlling page aside
constexpr auto kRequestDeadline = 2s;  // the whole request (line, headers, body) arrives by then
constexpr auto kWriteTimeout = 5s;     // a reader that takes nothing this long is dropped
constexpr auto kRunsRefresh = 5s;      // recent runs are read from the database this often

// One request per connection, read against a deadline for the whole of it (httplib's own stream
// times out each read, so a client sending a byte a second holds a thread for ever).
class DeadlineStream final : public httplib::Stream {
 public:
  DeadlineStream(int sock, Clock::time_point deadline) : sock_(sock), deadline_(deadline) {}
  bool is_readable() const override {
    if (pos_ < buf_.size()) return true;
    return wait(POLLIN, deadline_);
  }
  bool is_writable() const override { return wait(POLLOUT, Clock::now() + kWriteTimeout); }
  ssize_t read(char* ptr, size_t size) override {
    if (pos_ == buf_.size()) {
      if (!wait(POLLIN, deadline_)) return -1;
      buf_.resize(4096);
      const ssize_t n = ::recv(sock_, buf_.data(), buf_.size(), 0);
      if (n <= 0) return n < 0 ? -1 : 0;
      buf_.resize(static_cast<size_t>(n));
      pos_ = 0;
    }
    const size_t n = std::min(size, buf_.size() - pos_);
    std::memcpy(ptr, buf_.data() + pos_, n);
    pos_ += n;
    return static_cast<ssize_t>(n);
  }
  ssize_t write(const char* ptr, size_t size) override {
    if (!is_writable()) return -1;
    return ::send(sock_, ptr, size, MSG_NOSIGNAL);
  }
  void get_remote_ip_and_port(std::string& ip, int& port) const override {
    address(::getpeername, ip, port);
  }
  void get_local_ip_and_port(std::string& ip, int& port) const override {
    address(::getsockname, ip, port);
  }
  socket_t socket() const override { return sock_; }

 private:
  bool wait(short what, Clock::time_point until) const {
    for (;;) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
      if (left.count() <= 0) return false;
      pollfd p{sock_, what, 0};
      const int r = ::poll(&p, 1, static_cast<int>(left.count()));
      if (r > 0) return (p.revents & (what | POLLHUP | POLLERR)) != 0;
      if (r == 0 || errno != EINTR) return false;
    }
  }
  template <typename F>
  void address(F&& get, std::string& ip, int& port) const {
    sockaddr_storage a{};
    socklen_t len = sizeof a;
    char host[NI_MAXHOST] = "", serv[NI_MAXSERV] = "";
    if (get(sock_, reinterpret_cast<sockaddr*>(&a), &len) == 0 &&
        ::getnameinfo(reinterpret_cast<sockaddr*>(&a), len, host, sizeof host, serv, sizeof serv,
                      NI_NUMERICHOST | NI_NUMERICSERV) == 0) {
      ip = host;
      port = std::atoi(serv);
    }
  }
  int sock_;
  Clock::time_point deadline_;
  std::string buf_;
  size_t pos_ = 0;
};

// httplib's server with each connection served through a DeadlineStream and counted per address.
class GuardedServer final : public httplib::Server {
 public:
  // httplib listens with a backlog of 5: a burst of connections (a page's files, or 64 slow
  // clients) would wait on the kernel's SYN-ACK retries, a second and more. Listening again on
  // the bound socket takes the system's maximum.
  void raise_backlog() { ::listen(svr_sock_, SOMAXCONN); }
  int connections_from(const std::string& ip) {
    std::lock_guard<std::mutex> g(m_);
    const auto it = per_ip_.find(ip);
    return it == per_ip_.end() ? 0 : it->second;
  }

 private:
  bool process_and_close_socket(socket_t sock) override {
    DeadlineStream strm(sock, Clock::now() + kRequestDeadline);
    std::string ip;
    int port = 0;
    strm.get_remote_ip_and_port(ip, port);
    {
      std::lock_guard<std::mutex> g(m_);
      ++per_ip_[ip];
    }
    bool closed = false;
    const bool ok = process_request(strm, true, closed, nullptr);
    {
      std::lock_guard<std::mutex> g(m_);
      if (--per_ip_[ip] == 0) per_ip_.erase(ip);
    }
    ::shutdown(sock, SHUT_RDWR);
    ::close(sock);
    return ok;
  }
  std::mutex m_;
  std::map<std::string, int> per_ip_;
};

// A Host header names this station (an address literal, localhost or this machine's name), not a
// name an attacker's DNS points here (DNS rebinding).
bool host_is_ours(std::string host) {
  if (host.empty()) return false;
  if (host.front() == '[') return host.find(']') != std::string::npos;  // an IPv6 literal
  if (const size_t colon = host.rfind(':'); colon != std::string::npos) host.resize(colon);
  std::transform(host.begin(), host.end(), host.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  in_addr v4{};
  if (::inet_pton(AF_INET, host.c_str(), &v4) == 1) return true;
  if (host == "localhost" || host.ends_with(".localhost")) return true;
  char name[256] = "";
  if (::gethostname(name, sizeof name - 1) != 0) return false;
  std::string me = name;
  std::transform(me.begin(), me.end(), me.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return host == me || host == me + ".local" || host.rfind(me + ".", 0) == 0;
}

void reply(httplib::Response& res, int status, const nlohmann::json& body) {
  res.status = status;
  res.set_content(body.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace),
                  "application/json");
}
void refuse(httplib::Response& res, int status, const std::string& why) {
  reply(res, status, {{"error", why}});
}

std::string content_type(const fs::path& p) {
  const std::string e = p.extension().string();
  if (e == ".html") return "text/html; charset=utf-8";
  if (e == ".png") return "image/png";
  if (e == ".json") return "application/json";
  if (e == ".xml") return "application/xml";
  if (e == ".js") return "text/javascript";
  if (e == ".css") return "text/css";
  return "text/plain; charset=utf-8";  // csv, idx, logs: shown, never run
}

// A unit serial as a scanner or a person types it (bench::serial_problem: the rule every serial
// follows).
std::optional<std::string> bad_serial(const std::string& s) {
  if (s.empty()) return "enter the unit's serial number";
  if (const std::string why = bench::serial_problem(s); !why.empty()) return why;
  return std::nullopt;
}

}  // namespace

std::string random_token() {
  std::random_device rd;  // /dev/urandom on Linux
  char b[33];
  for (int i = 0; i < 4; ++i) std::snprintf(b + 8 * i, 9, "%08x", rd());
  return b;
}

struct Server::Impl {
  explicit Impl(Server& s) : self(s) {}
  Server& self;
  GuardedServer http;
  std::mutex m;
  std::thread runner, ticker;
  bool running = false;
  std::shared_ptr<bench::StopHandle> run_stop;  // the run under way's (it keeps a stop asked early)
  std::atomic<bool> stopping{false};
  struct Lease {
    std::string id;
    bool attached = false;
    Clock::time_point claimed;
    int streams = 0;  // event streams open with its id: it ends when the last one closes
  };
  std::optional<Lease> lease;
  int viewers = 0;  // open event streams
  int port = 0;
  std::mutex runs_m;
  nlohmann::json runs_cache = nlohmann::json::array();
  std::thread refresher;

  void update_runs() {
    nlohmann::json a = recent_runs();
    std::lock_guard<std::mutex> g(runs_m);
    runs_cache = std::move(a);
  }
  // Recent runs from the database every kRunsRefresh (and by the runner when a run has ended),
  // on threads of their own: no request waits on the database.
  void refresh_runs() {
    pthread_setname_np(pthread_self(), "station runs");
    auto next = Clock::now();
    while (!stopping) {
      if (Clock::now() >= next) {
        update_runs();
        next = Clock::now() + kRunsRefresh;
      }
      std::this_thread::sleep_for(100ms);
    }
  }

  // ---- control

  bool lease_free() const {  // m held
    return !lease || (!lease->attached && Clock::now() - lease->claimed > kLeaseUnattached);
  }

  /// The token, and the control lease when a page holds it; refuses (true) otherwise.
  bool refused(const httplib::Request& req, httplib::Response& res) {
    if (req.get_header_value("X-Hilbench-Token") != self.opt_.token) {
      refuse(res, 403, "this request controls the station: it needs the token the station printed");
      return true;
    }
    std::lock_guard<std::mutex> g(m);
    if (!lease_free() && req.get_header_value("X-Hilbench-Control") != lease->id) {
      refuse(res, 409, "the station is controlled from another browser");
      return true;
    }
    return false;
  }

  void claim(const httplib::Request& req, httplib::Response& res) {
    if (req.get_header_value("X-Hilbench-Token") != self.opt_.token)
      return refuse(res, 403, "wrong or missing token");
    std::lock_guard<std::mutex> g(m);
    // A page reloaded in its tab shows the lease it had (kept in the tab's sessionStorage): it
    // gets it back at once, rather than waiting for the station to notice its old stream closed.
    if (lease && !req.get_header_value("X-Hilbench-Control").empty() &&
        req.get_header_value("X-Hilbench-Control") == lease->id) {
      lease->claimed = Clock::now();
      note(spdlog::level::info, "control kept by a reloaded page from " + req.remote_addr);
      return reply(res, 200, {{"control", lease->id}});
    }
    if (!lease_free()) return refuse(res, 409, "the station is controlled from another browser");
    lease = Lease{random_token(), false, Clock::now()};
    note(spdlog::level::info, "control taken from " + req.remote_addr);
    reply(res, 200, {{"control", lease->id}});
  }

  void start(const httplib::Request& req, httplib::Response& res) {
    if (refused(req, res)) return;
    std::string unit, profile;
    try {
      const auto body = nlohmann::json::parse(req.body);
      unit = body.at("unit").get<std::string>();
      profile = body.at("profile").get<std::string>();
    } catch (const std::exception&) {
      return refuse(res, 400, "the body must be {\"unit\": SERIAL, \"profile\": ID}, two strings");
    }
    if (const auto why = bad_serial(unit)) return refuse(res, 400, *why);
    const auto& ps = self.opt_.profiles;
    const auto it =
        std::find_if(ps.begin(), ps.end(), [&](const auto& p) { return p.id == profile; });
    if (it == ps.end()) return refuse(res, 400, "no profile '" + profile + "' on this station");
    std::lock_guard<std::mutex> g(m);
    if (running) return refuse(res, 409, "a run is under way");
    if (stopping) return refuse(res, 503, "the station is stopping");
    if (runner.joinable()) runner.join();
    bench::RunOptions o = self.opt_.base;
    o.profile_path = it->path;
    o.unit = unit;
    o.out_dir = self.opt_.new_run_dir();
    o.observers = {&self.hub_};
    o.stop = run_stop = std::make_shared<bench::StopHandle>();
    o.confirm_motion = [this](const bench::Profile& p, const std::string& uri) {
      char q[400];
      std::snprintf(q, sizeof q,
                    "Move the turntable at %s through %zu steps of profile '%s' (about %.0f s)? Is "
                    "the table clear and the unit mounted?",
                    uri.c_str(), p.steps.size(), p.name.c_str(), p.nominal_duration_s());
      return self.hub_.ask_confirmation(q, 300s);
    };
    const std::string run_id = fs::path(o.out_dir).filename().string();
    running = true;
    self.hub_.begin_run(unit, it->id, run_id);
    std::printf("station: run %s: unit %s, profile %s\n", run_id.c_str(), unit.c_str(),
                it->id.c_str());
    note(spdlog::level::info, "run " + run_id + ": unit " + unit + ", profile " + it->id +
                                  ", started from " + req.remote_addr);
    std::fflush(stdout);
    runner = std::thread([this, o, run_id]() mutable {
      bench::RunResult r;
      bench::TerminalProgress warnings(true, false);  // the page has the rest
      o.observers.insert(o.observers.begin(), &warnings);
      try {
        r = bench::run_profile(o);
      } catch (const std::exception& e) {  // a profile refused before anything started
        r.outcome = core::Outcome::kError;
        r.reason = e.what();
      }
      std::string report;
      if (!r.run_dir.empty() && fs::exists(r.run_dir)) {
        if (self.opt_.draw_report) self.opt_.draw_report(r.run_dir);
        if (fs::exists(fs::path(r.run_dir) / "report.html"))
          report = "/runs/" + run_id + "/report.html";
      }
      std::printf("station: run %s: %s%s%s\n", run_id.c_str(), core::to_string(r.outcome).c_str(),
                  r.reason.empty() ? "" : " - ", r.reason.c_str());
      note(core::accepted(r.outcome) ? spdlog::level::info : spdlog::level::warn,
           "run " + run_id + ": " + core::to_string(r.outcome) +
               (r.reason.empty() ? "" : " - " + r.reason));
      std::fflush(stdout);
      update_runs();  // its row is listed by the time a page hears the verdict
      self.hub_.end_run(r.outcome, r.reason, report);
      std::lock_guard<std::mutex> g2(m);
      running = false;
    });
    reply(res, 202, {{"run", run_id}});
  }

  void stop_run(const std::string& why) {
    std::lock_guard<std::mutex> g(m);
    if (!running) return;
    run_stop->request(why);
    self.hub_.answer(false);
  }

  // ---- viewers

  void events(const httplib::Request& req, httplib::Response& res) {
    const std::string control = req.get_param_value("control");
    {
      std::lock_guard<std::mutex> g(m);
      if (viewers >= kMaxViewers)
        return refuse(
            res, 503,
            "too many pages watch this station (" + std::to_string(kMaxViewers) + "): close one");
      ++viewers;
      // A reloaded page whose old stream closed (ending the lease) before its new one opened:
      // no other page holds control, so the lease it was given goes on (the token shown again:
      // a page without it can never hold the lease and keep the operator's page from it).
      if (!control.empty() && !lease && req.get_param_value("token") == self.opt_.token)
        lease = Lease{control, false, Clock::now()};
      if (!control.empty() && lease && lease->id == control) {
        lease->attached = true;
        ++lease->streams;
      }
    }
    struct Cursor {
      uint64_t seq = 0;
      bool started = false;
    };
    auto cur = std::make_shared<Cursor>();
    res.set_header("Cache-Control", "no-store");
    res.set_header("X-Accel-Buffering", "no");
    res.set_chunked_content_provider(
        "text/event-stream",
        [this, cur](size_t, httplib::DataSink& sink) {
          auto send = [&](const Event& e) {
            const std::string s = "event: " + e.type + "\nid: " + std::to_string(e.seq) +
                                  "\ndata: " + e.data + "\n\n";
            return sink.write(s.data(), s.size());
          };
          if (stopping) {
            sink.done();
            return true;
          }
          if (!cur->started) {
            // Named so the benchmark can tell what watching costs (tests/bench/station_view.py).
            pthread_setname_np(pthread_self(), "station viewer");
            const Event snap = self.hub_.snapshot();
            cur->seq = snap.seq;
            cur->started = true;
            return send(snap);
          }
          auto evs = self.hub_.events_after(cur->seq, 1000ms);
          if (!evs) {  // fell behind what the hub keeps: start again from a snapshot
            const Event snap = self.hub_.snapshot();
            cur->seq = snap.seq;
            return send(snap);
          }
          if (evs->empty()) return sink.write(": keep-alive\n\n", 14);  // finds a closed page
          for (const auto& e : *evs) {
            if (!send(e)) return false;
            cur->seq = e.seq;
          }
          return true;
        },
        [this, control](bool) {
          // The page that held control has gone (its last stream: a reconnect opens the next
          // before the old one closes): another may take it. The run goes on.
          std::lock_guard<std::mutex> g(m);
          --viewers;
          if (!control.empty() && lease && lease->id == control && --lease->streams <= 0)
            lease.reset();
        });
  }

  void serve_run_file(const httplib::Request& req, httplib::Response& res) {
    // /runs/<run>/<file>: a run folder's files, nothing above it.
    static const std::regex seg("[A-Za-z0-9_][A-Za-z0-9_.\\-]*");
    const std::string rest = req.matches[1];
    fs::path rel;
    size_t from = 0;
    while (from <= rest.size()) {
      const size_t slash = std::min(rest.find('/', from), rest.size());
      const std::string part = rest.substr(from, slash - from);
      if (!std::regex_match(part, seg)) return refuse(res, 404, "no such file");
      rel /= part;
      from = slash + 1;
    }
    std::error_code ec;
    const fs::path root = fs::canonical(self.opt_.runs_dir, ec);
    const fs::path file = fs::canonical(root / rel, ec);
    // A hard link names a file that may live anywhere: a run writes none, so none is served.
    struct stat st {};
    if (ec || !fs::is_regular_file(file) ||
        std::mismatch(root.begin(), root.end(), file.begin()).first != root.end() ||
        !fs::exists(root / *rel.begin() / "manifest.json") || ::stat(file.c_str(), &st) != 0 ||
        st.st_nlink != 1)
      return refuse(res, 404, "no such file");
    // Streamed in pieces: a long run's CSVs are large.
    auto in = std::make_shared<std::ifstream>(file, std::ios::binary);
    res.set_content_provider(static_cast<size_t>(fs::file_size(file)), content_type(file),
                             [in](size_t offset, size_t length, httplib::DataSink& sink) {
                               std::vector<char> buf(std::min<size_t>(length, 1 << 16));
                               in->seekg(static_cast<std::streamoff>(offset));
                               in->read(buf.data(), static_cast<std::streamsize>(buf.size()));
                               const auto got = static_cast<size_t>(in->gcount());
                               return got > 0 && sink.write(buf.data(), got);
                             });
  }

  nlohmann::json recent_runs() {
    nlohmann::json a = nlohmann::json::array();
    const std::string& db = self.opt_.base.db_path;
    if (db.empty() || (!records::is_postgres_uri(db) && !fs::exists(db))) return a;
    std::error_code ec;
    const fs::path root = fs::weakly_canonical(self.opt_.runs_dir, ec);
    std::vector<bench::HistoryRow> rows;
    try {
      rows = bench::run_history(db, "", 20);
    } catch (const std::exception& e) {  // a server away for now: the page lists nothing
      std::fprintf(stderr, "hilbench: station view: recent runs: %s\n", e.what());
      note(spdlog::level::warn, std::string("recent runs: ") + e.what());
      return a;
    }
    for (const auto& r : rows) {
      nlohmann::json e = {{"id", r.id},           {"start_utc", r.start_utc},
                          {"unit", r.unit},       {"station", r.station},
                          {"profile", r.profile}, {"outcome", r.outcome},
                          {"reason", r.reason},   {"report", nullptr}};
      // A one-unit run's folder is the unit's; on a table of several each unit's row names its
      // folder RUN/units/SERIAL, which has a report of its own.
      const fs::path dir = fs::weakly_canonical(r.run_dir, ec);
      if (!ec && fs::exists(dir / "report.html")) {
        if (dir.parent_path() == root)
          e["report"] = "/runs/" + dir.filename().string() + "/report.html";
        else if (dir.parent_path().filename() == "units" &&
                 dir.parent_path().parent_path().parent_path() == root)
          e["report"] = "/runs/" + dir.parent_path().parent_path().filename().string() + "/units/" +
                        dir.filename().string() + "/report.html";
      }
      a.push_back(e);
    }
    return a;
  }

  // The controlling page's request: its lease's id in the header (API) or the query (events).
  bool from_controller(const httplib::Request& req) {
    std::string id = req.get_header_value("X-Hilbench-Control");
    if (id.empty()) id = req.get_param_value("control");
    std::lock_guard<std::mutex> g(m);
    return !id.empty() && lease && lease->id == id;
  }

  void routes() {
    http.new_task_queue = [] { return new httplib::ThreadPool(kThreads); };
    http.set_payload_max_length(64 * 1024);  // the API's bodies are a few bytes
    http.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      if (!host_is_ours(req.get_header_value("Host"))) {
        refuse(res, 421,
               "Host '" + req.get_header_value("Host").substr(0, 80) +
                   "' is not this station's address");
        return httplib::Server::HandlerResponse::Handled;
      }
      // Capacity kept for the page in control: Stop answers whatever else one address holds.
      if (http.connections_from(req.remote_addr) > kMaxPerClient && !from_controller(req)) {
        refuse(res, 503,
               "too many connections from " + req.remote_addr + " (" +
                   std::to_string(kMaxPerClient) + " at most): close some and try again");
        return httplib::Server::HandlerResponse::Handled;
      }
      return httplib::Server::HandlerResponse::Unhandled;
    });
    http.set_post_routing_handler([](const httplib::Request& req, httplib::Response& res) {
      // The page's scripts are its own files only: text from a profile or a serial never runs. A
      // run's report (its own inline style, every string escaped) runs only the files hilbench
      // wrote beside it (its 3D view), never inline script; CSVs are served as text/csv, nosniff.
      res.set_header("Content-Security-Policy",
                     req.path.rfind("/runs/", 0) == 0
                         ? "default-src 'none'; img-src 'self'; style-src 'unsafe-inline'; "
                           "script-src 'self'; frame-ancestors 'none'"
                         : "default-src 'self'; img-src 'self' data:; object-src 'none'; "
                           "frame-ancestors 'none'");
      res.set_header("X-Content-Type-Options", "nosniff");
      res.set_header("Referrer-Policy", "no-referrer");
    });
    if (!http.set_mount_point("/", self.opt_.web_dir))
      throw Error(self.opt_.web_dir + ": the station page's folder is missing");
    http.Get("/api/status", [this](const httplib::Request&, httplib::Response& res) {
      reply(res, 200, self.hub_.status());
    });
    http.Get("/api/profiles", [this](const httplib::Request&, httplib::Response& res) {
      nlohmann::json a = nlohmann::json::array();
      for (const auto& p : self.opt_.profiles) {
        nlohmann::json steps = nlohmann::json::array();
        for (const auto& st : p.steps)
          steps.push_back({{"kind", st.kind}, {"label", st.label}, {"duration_s", st.duration_s}});
        a.push_back({{"id", p.id},
                     {"name", p.name},
                     {"description", p.description},
                     {"duration_s", p.duration_s},
                     {"steps", steps}});
      }
      reply(res, 200, a);
    });
    http.Get("/api/runs", [this](const httplib::Request&, httplib::Response& res) {
      // What the refresher read last: a database that hangs holds its thread, never a request's.
      std::lock_guard<std::mutex> g(runs_m);
      reply(res, 200, runs_cache);
    });
    http.Get("/api/events",
             [this](const httplib::Request& q, httplib::Response& r) { events(q, r); });
    http.Post("/api/control",
              [this](const httplib::Request& q, httplib::Response& r) { claim(q, r); });
    http.Post("/api/start",
              [this](const httplib::Request& q, httplib::Response& r) { start(q, r); });
    http.Post("/api/stop", [this](const httplib::Request& q, httplib::Response& r) {
      if (refused(q, r)) return;
      note(spdlog::level::warn, "stop pressed from " + q.remote_addr);
      stop_run("stopped from the station view");
      reply(r, 200, self.hub_.status());
    });
    http.Post("/api/confirm", [this](const httplib::Request& q, httplib::Response& r) {
      if (refused(q, r)) return;
      bool yes = false;
      try {
        yes = nlohmann::json::parse(q.body).value("yes", false);
      } catch (const std::exception&) {
      }
      note(spdlog::level::info,
           std::string("motion ") + (yes ? "confirmed" : "refused") + " from " + q.remote_addr);
      self.hub_.answer(yes);
      reply(r, 200, {{"yes", yes}});
    });
    http.Get(R"(/runs/(.+))",
             [this](const httplib::Request& q, httplib::Response& r) { serve_run_file(q, r); });
  }
};

Server::Server(ServerOptions opt)
    : impl_(std::make_unique<Impl>(*this)),
      opt_(std::move(opt)),
      hub_(opt_.base.station, opt_.base.sim ? "simulated" : "hardware") {
  impl_->routes();
}

Server::~Server() {
  stop();
  if (impl_->ticker.joinable()) impl_->ticker.join();
  if (impl_->refresher.joinable()) impl_->refresher.join();
  if (impl_->runner.joinable()) impl_->runner.join();
}

int Server::bind() {
  const int port = opt_.port == 0
                       ? impl_->http.bind_to_any_port(opt_.host)
                       : (impl_->http.bind_to_port(opt_.host, opt_.port) ? opt_.port : -1);
  if (port <= 0)
    throw Error("cannot listen on " + opt_.host + ":" + std::to_string(opt_.port) +
                " (in use, or not an address of this machine)");
  impl_->http.raise_backlog();
  impl_->port = port;
  return port;
}

void Server::serve() {
  impl_->refresher = std::thread([this] { impl_->refresh_runs(); });
  impl_->ticker = std::thread([this] {
    pthread_setname_np(pthread_self(), "station ticker");
    while (!impl_->stopping) {
      hub_.flush_live();
      std::this_thread::sleep_for(25ms);  // a sample waits at most this long; the budget is 100 ms
    }
  });
  impl_->http.listen_after_bind();
  // Stopped: the run under way ends ABORTED with its files, then the last viewers are let go.
  impl_->stop_run("the station was stopped");
  if (impl_->runner.joinable()) impl_->runner.join();
  impl_->stopping = true;
  hub_.wake_all();
  if (impl_->ticker.joinable()) impl_->ticker.join();
  if (impl_->refresher.joinable()) impl_->refresher.join();
}

void Server::stop() {
  if (impl_->http.is_running()) {
    impl_->stopping = true;
    hub_.wake_all();
    impl_->http.stop();
  }
}

int serve_station(ServerOptions opt, const std::string& profiles_dir,
                  const std::function<bool()>& stop_requested) {
  opt.profiles = profiles_in(profiles_dir);
  if (opt.profiles.empty()) throw Error("station: no profile to offer");
  if (opt.token.empty()) opt.token = random_token();
  if (opt.token.size() < 16)
    throw Error(
        "--token: at least 16 characters (a short one is guessed); without "
        "--token the station makes a random one");
  Server server(opt);
  const int port = server.bind();
  const std::string url = "http://" + opt.host + ":" + std::to_string(port) + "/";
  open_station_log(opt.runs_dir);
  note(spdlog::level::info, std::string("hilbench ") + kCodeVersion + " station view listening: " +
                                url + (opt.base.sim ? " (simulated devices)" : ""));
  std::printf("listening: %s\ntoken: %s\n", url.c_str(), opt.token.c_str());
  std::printf("control it at %s?token=%s (without the token the page only watches); Ctrl-C stops\n",
              url.c_str(), opt.token.c_str());
  std::fflush(stdout);
  // Ctrl-C: the run under way ends ABORTED (the signal handler asked it), then the server stops.
  std::atomic<bool> served{false};
  std::thread watch([&] {
    while (!stop_requested() && !served) std::this_thread::sleep_for(100ms);
    server.stop();
  });
  try {
    server.serve();
  } catch (...) {
    served = true;
    watch.join();
    throw;
  }
  served = true;
  watch.join();
  return 0;
}

}  // namespace hilbench::station

int hilbench_station_serve(hilbench::station::ServerOptions* opt, const std::string* profiles_dir,
                           const std::function<bool()>* stop_requested) {
  return hilbench::station::serve_station(std::move(*opt), *profiles_dir, *stop_requested);
}
