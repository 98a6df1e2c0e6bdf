#pragma once
// Reference geomagnetic field: WMM2025 through GeographicLib's MagneticModel.
#include <memory>
#include <string>

namespace GeographicLib {
class MagneticModel;
}

namespace hilbench::analysis {

/// The field at a place and time in the local north-east-down frame.
struct FieldNed {
  double north_nT = 0, east_nT = 0, down_nT = 0;
  double total_nT() const;
  double horizontal_nT() const;
  double declination_deg() const;  // east of true north positive
  double inclination_deg() const;  // down positive
};

class ReferenceField {
 public:
  /// Loads model `name` (GeographicLib format) from `dir`; throws std::runtime_error naming the
  /// file.
  explicit ReferenceField(const std::string& dir, const std::string& name = "wmm2025");
  ~ReferenceField();
  /// lat_deg, lon_deg geodetic; alt_hae_m above the WGS84 ellipsoid; t_year fractional year.
  FieldNed at(double lat_deg, double lon_deg, double alt_hae_m, double t_year) const;
  std::string model_name() const;
  double min_year() const;
  double max_year() const;

 private:
  std::unique_ptr<GeographicLib::MagneticModel> model_;
};

/// "YYYY-MM-DD" (or a fractional year "2027.5") -> fractional year; throws std::invalid_argument.
double fractional_year(const std::string& date);

}  // namespace hilbench::analysis
