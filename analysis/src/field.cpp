#include "hilbench/analysis/field.hpp"

#include <GeographicLib/MagneticModel.hpp>
#include <GeographicLib/Utility.hpp>

#include <cmath>
#include <stdexcept>

namespace hilbench::analysis {

namespace {
constexpr double kDeg = 57.29577951308232;
}

double FieldNed::total_nT() const {
  return std::sqrt(north_nT * north_nT + east_nT * east_nT + down_nT * down_nT);
}
double FieldNed::horizontal_nT() const {
  return std::hypot(north_nT, east_nT);
}
double FieldNed::declination_deg() const {
  return std::atan2(east_nT, north_nT) * kDeg;
}
double FieldNed::inclination_deg() const {
  return std::atan2(down_nT, horizontal_nT()) * kDeg;
}

ReferenceField::ReferenceField(const std::string& dir, const std::string& name) {
  try {
    model_ = std::make_unique<GeographicLib::MagneticModel>(name, dir);
  } catch (const GeographicLib::GeographicErr& e) {
    throw std::runtime_error("magnetic model '" + name + "' in " + dir + ": " + e.what());
  }
}

ReferenceField::~ReferenceField() = default;

FieldNed ReferenceField::at(double lat_deg, double lon_deg, double alt_hae_m, double t_year) const {
  double bx = 0, by = 0, bz = 0;  // GeographicLib: east, north, up
  (*model_)(t_year, lat_deg, lon_deg, alt_hae_m, bx, by, bz);
  return FieldNed{by, bx, -bz};
}

std::string ReferenceField::model_name() const {
  return model_->MagneticModelName();
}
double ReferenceField::min_year() const {
  return model_->MinTime();
}
double ReferenceField::max_year() const {
  return model_->MaxTime();
}

double fractional_year(const std::string& date) {
  try {
    return GeographicLib::Utility::fractionalyear<double>(date);
  } catch (const GeographicLib::GeographicErr& e) {
    throw std::invalid_argument("date '" + date + "': " + e.what() + " (expected YYYY-MM-DD)");
  }
}

}  // namespace hilbench::analysis
