#pragma once
// Attitude from the turntable and from the paper's equations (Li et al. 2023, eqs 1-3).
#include <Eigen/Dense>
#include <vector>

namespace hilbench::analysis {

/// Body-to-navigation (NED) rotation for the gimbal order yaw (outer), pitch (middle), roll
/// (inner): R_nb = Rz(yaw) * Ry(pitch) * Rx(roll). The body field is R_nb^T * h_n (eq 1 with the
/// full DCM).
Eigen::Matrix3d rotation_nb(double roll_deg, double pitch_deg, double yaw_deg);

/// Eq 3: roll from the body field's y and z components, given yaw and pitch and the
/// navigation-frame field h_n (any unit). Returns degrees in (-180, 180].
double roll_from_field(const Eigen::Vector3d& h_b, const Eigen::Vector3d& h_n, double pitch_deg,
                       double yaw_deg);

/// Eq 2: flight-path pitch (up positive) and heading from NED velocity.
struct FlightPath {
  double pitch_deg;
  double heading_deg;
};
FlightPath flight_path_from_velocity(double vn_mps, double ve_mps, double vd_mps);

/// Eqs 4-6: a body spinning about its x axis sees h_by = A sin(g + a), h_bz = A cos(g + a); the
/// spin rate is the rate of that phase. Least-squares slope of the unwrapped phase atan2(h_by,
/// h_bz) over the samples (t_s strictly increasing), in degrees per second, signed as eq 3's roll
/// (the phase is roll + a).
double spin_rate_dps(const std::vector<double>& t_s, const std::vector<double>& h_by,
                     const std::vector<double>& h_bz);

/// Magnetic heading (deg, clockwise from magnetic north, in (-180, 180]) of a body-frame field
/// with the body's roll and pitch known (a compass's tilt compensation): the azimuth of the field
/// turned into the level frame, Ry(pitch) Rx(roll) field_body.
double tilt_compensated_heading_deg(const Eigen::Vector3d& field_body, double roll_deg,
                                    double pitch_deg);

/// A compass's heading error (deg, signed, in (-180, 180]) for a body-frame field reading at a
/// known attitude: the reading's tilt-compensated heading against that of the reference field h_n
/// (NED) seen at the same attitude (which is yaw - declination).
double heading_error_deg(const Eigen::Vector3d& field_body, double roll_deg, double pitch_deg,
                         double yaw_deg, const Eigen::Vector3d& h_n);

/// Wraps an angle difference into (-180, 180].
double wrap_deg(double a);

}  // namespace hilbench::analysis
