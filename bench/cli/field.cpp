// hilbench field: the reference field (WMM2025) at a site and date.
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>

#include "command.hpp"
#include "hilbench/analysis/field.hpp"
#include "hilbench/app/paths.hpp"

namespace hilbench::cli {

namespace {

int cmd_field(double lat, double lon, double alt, const std::string& date) {
  const analysis::ReferenceField wmm(app::magnetic_dir());
  const double year = analysis::fractional_year(date);  // at() refuses one outside the model
  const auto f = wmm.at(lat, lon, alt, year);
  nlohmann::json j = {{"north_nT", f.north_nT},
                      {"east_nT", f.east_nT},
                      {"down_nT", f.down_nT},
                      {"total_nT", f.total_nT()},
                      {"horizontal_nT", f.horizontal_nT()},
                      {"declination_deg", f.declination_deg()},
                      {"inclination_deg", f.inclination_deg()},
                      {"model", "WMM2025"},
                      {"date", date},
                      {"lat_deg", lat},
                      {"lon_deg", lon},
                      {"alt_m", alt}};
  std::cout << j.dump(2) << '\n';
  return 0;
}

class FieldCommand final : public Command {
 public:
  explicit FieldCommand(CLI::App& app)
      : Command(app, "field", "Reference field (WMM2025) at a site and date, as JSON") {
    sub_.add_option("--lat", lat_, "Latitude, degrees")->required()->check(finite_in(-90, 90));
    sub_.add_option("--lon", lon_, "Longitude, degrees")->required()->check(finite_in(-180, 180));
    sub_.add_option("--alt", alt_, "Height above the WGS84 ellipsoid, m")
        ->default_val(0)
        ->check(finite_in(-1e4, 1e6));
    sub_.add_option("--date", date_, "Date, YYYY-MM-DD")->required();
  }
  int run() override { return cmd_field(lat_, lon_, alt_, date_); }

 private:
  double lat_ = 0, lon_ = 0, alt_ = 0;
  std::string date_;
};

}  // namespace

std::unique_ptr<Command> add_field(CLI::App& app) {
  return std::make_unique<FieldCommand>(app);
}

}  // namespace hilbench::cli
