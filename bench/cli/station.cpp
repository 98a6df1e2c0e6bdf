// hilbench station: the station view, an operator's screen in the browser (docs/station-view.md).
#include <cstdio>
#include <filesystem>

#include "command.hpp"
#include "hilbench/app/module.hpp"
#include "hilbench/app/paths.hpp"
#include "hilbench/bench/station_file.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/station/server.hpp"

namespace hilbench::cli {

namespace {

class StationCommand final : public Command {
 public:
  explicit StationCommand(CLI::App& app)
      : Command(app, "station",
                "Serve the station view: a browser page to scan a unit, start a profile, watch it "
                "live and read the verdict") {
    sub_.add_option("--listen", listen_,
                    "HOST:PORT to serve on (port 0: any free one); another host than 127.0.0.1 "
                    "makes the station reachable from the network")
        ->default_val("127.0.0.1:8080");
    auto* sim =
        sub_.add_flag("--sim", ro_.sim, "Runs on simulated devices (as hilbench run --sim)");
    sub_.add_option("--sim-config", ro_.sim_config, "Simulator config YAML (as for run)")
        ->check(CLI::ExistingFile)
        ->needs(sim);
    sub_.add_option("--seed", ro_.seed, "Random seed of the simulation")
        ->default_val(1)
        ->check(CLI::NonNegativeNumber);
    sub_.add_option("--time-scale", ro_.time_scale,
                    "With --sim: at most K simulated seconds per wall second (default 1: real "
                    "time, so a person can watch and press Stop; 0: as fast as the host allows)")
        ->default_val(1)
        ->check(finite_in(0, 1e6))
        ->needs(sim);
    st_ = sub_.add_option("--station-config", ro_.station_config,
                          "The station file (turntable, units, receiver, limits); needed without "
                          "--sim. Motion is confirmed in the browser before anything moves")
              ->check(CLI::ExistingFile);
    station_id_ = sub_.add_option(
        "--station", ro_.station,
        "Station ID in the records (default: the station file's, else station-view)");
    sub_.add_option("--operator", ro_.operator_name, "Operator name in the records")
        ->default_val("unknown");
    sub_.add_option("--profiles", profiles_dir_,
                    "Folder whose *.yaml profiles the page offers (default " + app::fixtures_dir() +
                        "/profiles)");
    sub_.add_option("--runs", runs_dir_, "Folder the run folders are made in")->default_val("runs");
    db_ = add_db_option(sub_, ro_.db_path, true);
    sub_.add_flag("--compress", ro_.compress,
                  "Runs write their per-sample CSVs as .csv.gz (see run --compress)");
    sub_.add_option("--token", token_,
                    "Token for controlling requests (default: a random one, printed at start)");
  }

  int run() override {
    if (!ro_.sim && st_->empty())
      throw Error("station: give --sim, or --station-config FILE for the hardware");
    ro_.db_path = resolve_db(db_, ro_.db_path, ro_.station_config, ro_.sim);
    if (station_id_->count() == 0)
      ro_.station = ro_.station_config.empty()
                        ? "station-view"
                        : bench::load_station_file(ro_.station_config).station;
    station::ServerOptions so;
    const auto colon = listen_.rfind(':');
    if (colon == std::string::npos || colon == 0)
      throw Error("--listen " + listen_ + ": give HOST:PORT, e.g. 127.0.0.1:8080");
    so.host = listen_.substr(0, colon);
    try {
      size_t used = 0;
      so.port = std::stoi(listen_.substr(colon + 1), &used);
      if (used != listen_.size() - colon - 1 || so.port < 0 || so.port > 65535) throw 0;
    } catch (...) {
      throw Error("--listen " + listen_ + ": the port is not a number 0..65535");
    }
    so.web_dir = app::web_dir();
    if (!fs::exists(fs::path(so.web_dir) / "index.html"))
      throw Error(so.web_dir + ": no index.html (set HILBENCH_WEB to the page's folder)");
    fs::create_directories(runs_dir_);
    so.runs_dir = fs::absolute(runs_dir_).string();
    so.token = token_;
    so.base = ro_;
    so.new_run_dir = [root = so.runs_dir] { return fresh_run_dir(root); };
    so.draw_report = [](const std::string& dir) { report(dir); };
    const std::string profiles =
        profiles_dir_.empty() ? app::fixtures_dir() + "/profiles" : profiles_dir_;
    const std::function<bool()> stop_requested = [] { return stop_signal() != 0; };
    // The server is a module of its own (cpp-httplib, OpenSSL, zlib, brotli: loaded by no other
    // command); it runs profiles through this executable's engine.
    void* module = app::load_module("libhilbench_station_view.so", "HILBENCH_STATION_MODULE",
                                    "the station view");
    auto* serve = app::module_function<decltype(hilbench_station_serve)>(
        module, "hilbench_station_serve", "the station view");
    return serve(&so, &profiles, &stop_requested);
  }

 private:
  bench::RunOptions ro_;
  std::string listen_ = "127.0.0.1:8080", profiles_dir_, runs_dir_ = "runs", token_;
  CLI::Option *st_ = nullptr, *station_id_ = nullptr, *db_ = nullptr;
};

}  // namespace

std::unique_ptr<Command> add_station(CLI::App& app) {
  return std::make_unique<StationCommand>(app);
}

}  // namespace hilbench::cli
