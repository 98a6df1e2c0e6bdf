#include "hilbench/analysis/field.hpp"
#include "hilbench/core/error.hpp"

#include <GeographicLib/MagneticModel.hpp>
#include <GeographicLib/Utility.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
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
    throw Error("magnetic model '" + name + "' in " + dir + ": " + e.what());
  }
}

ReferenceField::~ReferenceField() = default;

FieldNed ReferenceField::at(double lat_deg, double lon_deg, double alt_hae_m, double t_year) const {
  if (!(std::abs(lat_deg) <= 90) || !std::isfinite(lon_deg) || !std::isfinite(alt_hae_m))
    throw std::invalid_argument("site: latitude within [-90, 90] deg, longitude and height finite");
  // Outside its epoch a model extrapolates silently; its makers give it five years.
  if (!(t_year >= model_->MinTime() && t_year <= model_->MaxTime())) {
    char b[160];
    std::snprintf(b, sizeof b, "date %.3f is outside %s's validity [%.1f, %.1f]", t_year,
                  model_->MagneticModelName().c_str(), model_->MinTime(), model_->MaxTime());
    throw std::invalid_argument(b);
  }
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
  // GeographicLib reads "26-06-01" as the year 26: a date is four digits, month and day.
  if (date.find('-') != std::string::npos) {
    const bool shape = date.size() == 10 && date[4] == '-' && date[7] == '-' &&
                       std::all_of(date.begin(), date.end(),
                                   [](char ch) { return ch == '-' || (ch >= '0' && ch <= '9'); });
    if (!shape) throw std::invalid_argument("date '" + date + "': expected YYYY-MM-DD");
  }
  try {
    return GeographicLib::Utility::fractionalyear<double>(date);
  } catch (const GeographicLib::GeographicErr& e) {
    throw std::invalid_argument("date '" + date + "': " + e.what() + " (expected YYYY-MM-DD)");
  }
}

}  // namespace hilbench::analysis
