#pragma once
// `hilbench station`: the operator's screen in a browser. An HTTP server (cpp-httplib) serving one
// page, a JSON API and the run's events as server-sent events; runs go through bench::run_profile
// like `hilbench run`, with the Hub as one more observer (docs/station-view.md).
#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/bench/run.hpp"
#include "hilbench/station/hub.hpp"

namespace httplib {
class Server;
}

namespace hilbench::station {

/// A profile the page offers, by its id (the file's stem); the page never names a path.
struct ProfileChoice {
  std::string id, path, name, description;
  double duration_s = 0;
  /// Its steps as the page lists them: kind (move, hold, sine, rate), label, nominal seconds.
  struct StepInfo {
    std::string kind, label;
    double duration_s = 0;
  };
  std::vector<StepInfo> steps;
};

/// The profiles in a folder (its *.yaml that load), sorted by id; a file that does not load is
/// skipped with a warning on stderr.
std::vector<ProfileChoice> profiles_in(const std::string& dir);

/// 128 random bits as 32 hex digits: the control token and the pages' control IDs.
std::string random_token();

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;       // 0: any free port
  std::string web_dir;   // the page's static files
  std::string runs_dir;  // run folders are made here; their files are served under /runs/
  std::string token;     // needed by every request that controls the station
  std::vector<ProfileChoice> profiles;
  /// What every run starts from (sim, sim config, seed, time scale, database, station file,
  /// station ID, operator); unit, profile, folder and observers are set per run.
  bench::RunOptions base;
  std::function<std::string()> new_run_dir;                 // a fresh folder path under runs_dir
  std::function<void(const std::string& dir)> draw_report;  // report.html and its plots
};

class Server {
 public:
  explicit Server(ServerOptions opt);
  ~Server();
  /// Binds; returns the port (the one chosen when opt.port is 0). Throws naming the address.
  int bind();
  /// Serves until stop(); a run under way is stopped (ABORTED) and waited for.
  void serve();
  void stop();
  Hub& hub() { return hub_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  ServerOptions opt_;
  Hub hub_;
};

/// `hilbench station` once its options are read: the profiles of profiles_dir offered (an error
/// when none loads), a random token when opt.token is empty, the server bound, its URL and token
/// printed, and served until stop_requested() (asked every 100 ms; a run under way ends ABORTED).
/// The executable reaches it through the station module (libhilbench_station_view.so,
/// hilbench_station_serve): only this command loads cpp-httplib and its libraries.
int serve_station(ServerOptions opt, const std::string& profiles_dir,
                  const std::function<bool()>& stop_requested);

}  // namespace hilbench::station

/// The station module's entry point (dlsym'd by name): serve_station.
extern "C" __attribute__((visibility("default"))) int hilbench_station_serve(
    hilbench::station::ServerOptions* opt, const std::string* profiles_dir,
    const std::function<bool()>* stop_requested);
