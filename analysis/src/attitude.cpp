#include "hilbench/analysis/attitude.hpp"

#include "hilbench/analysis/metrics.hpp"

#include <algorithm>
#include <cmath>

namespace hilbench::analysis {

namespace {
constexpr double kRad = 0.017453292519943295;
}

Eigen::Matrix3d rotation_nb(double roll_deg, double pitch_deg, double yaw_deg) {
  using Eigen::AngleAxisd;
  using Eigen::Vector3d;
  return (AngleAxisd(yaw_deg * kRad, Vector3d::UnitZ()) *
          AngleAxisd(pitch_deg * kRad, Vector3d::UnitY()) *
          AngleAxisd(roll_deg * kRad, Vector3d::UnitX()))
      .toRotationMatrix();
}

double roll_from_field(const Eigen::Vector3d& h_b, const Eigen::Vector3d& h_n, double pitch_deg,
                       double yaw_deg) {
  const double sp = std::sin(pitch_deg * kRad), cp = std::cos(pitch_deg * kRad);
  const double sy = std::sin(yaw_deg * kRad), cy = std::cos(yaw_deg * kRad);
  const double m = -sy * h_n.x() + cy * h_n.y();
  const double n = cy * sp * h_n.x() + sy * sp * h_n.y() + cp * h_n.z();
  return std::atan2(n * h_b.y() - m * h_b.z(), m * h_b.y() + n * h_b.z()) / kRad;
}

FlightPath flight_path_from_velocity(double vn, double ve, double vd) {
  // NED: down is positive, so climbing is -vd.
  return {std::atan2(-vd, std::hypot(vn, ve)) / kRad, std::atan2(ve, vn) / kRad};
}

double spin_rate_dps(const std::vector<double>& t, const std::vector<double>& y,
                     const std::vector<double>& z) {
  const size_t n = std::min({t.size(), y.size(), z.size()});
  if (n < 3) return std::nan("");
  // Unwrap the phase, then fit phase = c + w t by least squares (centred sums).
  std::vector<double> ph(n);
  double prev = 0, offset = 0;
  for (size_t i = 0; i < n; ++i) {
    const double p = std::atan2(y[i], z[i]);
    if (i) {
      const double d = p - prev;
      if (d > M_PI) offset -= 2 * M_PI;
      if (d < -M_PI) offset += 2 * M_PI;
    }
    prev = p;
    ph[i] = p + offset;
  }
  // With eq 3's m, n: h_by = rho sin(roll + a), h_bz = rho cos(roll + a), so the phase is roll + a.
  return least_squares_slope(std::vector<double>(t.begin(), t.begin() + static_cast<long>(n)), ph) /
         kRad;
}

double tilt_compensated_heading_deg(const Eigen::Vector3d& field_body, double roll_deg,
                                    double pitch_deg) {
  // R_nb = Rz(yaw) Ry(pitch) Rx(roll): the level frame's vector is Rz(yaw)^T h_n, whose azimuth
  // is -yaw from the field's own (north, east) direction, hence the sign of y.
  const Eigen::Vector3d v = rotation_nb(roll_deg, pitch_deg, 0.0) * field_body;
  return std::atan2(-v.y(), v.x()) / kRad;
}

double heading_error_deg(const Eigen::Vector3d& field_body, double roll_deg, double pitch_deg,
                         double yaw_deg, const Eigen::Vector3d& h_n) {
  const double declination_deg = std::atan2(h_n.y(), h_n.x()) / kRad;
  return wrap_deg(tilt_compensated_heading_deg(field_body, roll_deg, pitch_deg) -
                  (yaw_deg - declination_deg));
}

double wrap_deg(double a) {
  a = std::fmod(a + 180.0, 360.0);
  if (a <= 0) a += 360.0;
  return a - 180.0;
}

}  // namespace hilbench::analysis
