#pragma once
// Magnetometer calibration: hard iron (offset) and soft iron (matrix), calibrated = matrix * (raw -
// offset).
//  - paper:     Li et al. 2023 eqs 7-15 with the corrected formulas (docs/paper-notes.md)
//  - ellipsoid: general quadric, scale-free constraint on normalised data (origin-independent),
//               definiteness check, trimming of jump points
//  - truth:     m = A * R_nb^T * h_n + b solved for the full A and b (soft iron and misalignment)
#include <Eigen/Dense>
#include <array>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>
#include "hilbench/core/error.hpp"

namespace hilbench::analysis {

class CalibrationError : public Error {
 public:
  using Error::Error;
};

struct QualityGate {
  std::string name;
  double value;
  double limit;
  std::string rule;  // "<=" or ">="
  std::string unit;
  bool pass;
};

struct Calibration {
  std::string method;
  size_t n_samples = 0;
  size_t n_used = 0;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  Eigen::Matrix3d matrix = Eigen::Matrix3d::Identity();
  Eigen::Vector3d radii = Eigen::Vector3d::Zero();  // semi-axes, i-th nearest sensor axis i
  double field_magnitude = 0;   // radius of the sphere calibrated samples lie on
  double residual_rms_pct = 0;  // RMS of |calibrated| - field_magnitude, % of field_magnitude
  double condition = 0;         // condition number of the (normalised) design matrix
  bool definite = true;
  std::vector<double> coefficients;  // paper: a1..a9 of eq 7 (right-hand side 1)
  std::optional<Eigen::Vector3d>
      misalignment_deg;  // truth: roll, pitch, yaw of the sensor on the table
  std::vector<QualityGate> quality;
  /// Covariance of the fitted parameters (offset, then matrix^-1 row by row: the sensor model raw
  /// = matrix^-1 h + offset) under white noise on the samples; absent where the fit gives none
  /// (the paper's).
  std::optional<Eigen::Matrix<double, 12, 12>> parameter_cov;

  Eigen::Vector3d apply(const Eigen::Vector3d& raw) const { return matrix * (raw - offset); }
  bool passed() const;
};

/// The soft iron read as a sensor engineer reads it. The model raw = S h + offset, S =
/// matrix^-1: row i of S is sensor axis i's sensing direction scaled by its gain. So the scale
/// factor of axis i is |S_i| (1: reads the field 1:1) and the non-orthogonality of axes i, j is 90
/// deg minus the angle between S_i and S_j; neither depends on how the sensor is turned. The
/// rotation is the truth fit's misalignment; the ellipsoid fits leave it undetermined (symmetric
/// matrix by convention).
struct SoftIronParts {
  Eigen::Vector3d scale_factors;          // x, y, z
  Eigen::Vector3d non_orthogonality_deg;  // xy, xz, yz
  // 1 sigma of each (same units), and of the offset, from Calibration::parameter_cov.
  std::optional<Eigen::Vector3d> offset_sigma, scale_factors_sigma, non_orthogonality_sigma_deg;
};
SoftIronParts soft_iron_parts(const Calibration& cal);

/// Limits of the quality gates, in the units of the data unless said. Defaults documented in
/// docs/method.md (quality gates).
struct QualityLimits {
  double min_coverage = 0.70;          // fraction of 48 equal-area cells holding a sample
  double max_residual_pct = 1.5;       // residual RMS, % of the field
  double max_radius_error_pct = 15.0;  // fitted field magnitude against the expected, %
  double max_condition = 1e7;
  double max_offset = 1.0;    // |offset| per axis, same unit as data (gauss: half the +/-2 G range)
  double expected_field = 0;  // 0: not known, gate skipped
};

/// Eq 8 geometry from published coefficients a1..a9 with right-hand side `rhs` (+1 as eq 7 is
/// printed; the paper's published numbers follow rhs = -1, see docs/paper-notes.md).
struct EllipsoidGeometry {
  Eigen::Vector3d centre;
  Eigen::Vector3d radii;  // ordered to the nearest sensor axes
  Eigen::Matrix3d shape;  // A with (x - c)^T A (x - c) = 1, symmetric positive definite
};
EllipsoidGeometry geometry_from_coefficients(const std::array<double, 9>& a, double rhs);

Calibration fit_paper(std::span<const Eigen::Vector3d> m);
/// field_magnitude: radius to map onto (e.g. |WMM field| in the data's unit); 0 = fitted mean
/// radius.
Calibration fit_ellipsoid(std::span<const Eigen::Vector3d> m, double field_magnitude = 0);
/// R_nb: body-to-NED rotation of each sample (turntable truth); h_n: reference field, NED.
Calibration fit_truth(const std::vector<Eigen::Vector3d>& m,
                      const std::vector<Eigen::Matrix3d>& R_nb, const Eigen::Vector3d& h_n);
/// The same fit given the reference field in each sample's body frame, h_body[i] = R_nb^T h_n (a
/// third of the rotations' memory; |h_body[i]| is the field's magnitude, the same for all).
Calibration fit_truth_body(const std::vector<Eigen::Vector3d>& m,
                           const std::vector<Eigen::Vector3d>& h_body);
/// The same fit with h_body(i) computed when needed (a long run's truth from the table's polls need
/// not be stored: 24 bytes a sample); field_magnitude = |h_body(i)|.
Calibration fit_truth_field(std::span<const Eigen::Vector3d> m,
                            const std::function<Eigen::Vector3d(size_t)>& h_body,
                            double field_magnitude);

/// Adds the quality gates (coverage, residual, radius, condition, offset, definiteness).
void evaluate_quality(Calibration& cal, std::span<const Eigen::Vector3d> m,
                      const QualityLimits& lim);
/// The equal-area cell of a direction: band (6 of equal height in z) * 8 + sector (8 of azimuth
/// from -180 deg); -1 for a zero vector.
int sphere_cell(const Eigen::Vector3d& direction);
/// Fraction of 48 equal-area cells on the unit sphere hit by the calibrated directions.
double sphere_coverage(const std::vector<Eigen::Vector3d>& directions);

nlohmann::json to_json(const Calibration& cal);
Calibration calibration_from_json(const nlohmann::json& j);

}  // namespace hilbench::analysis
