#pragma once
// The GNSS seam's own words, of no receiver model: a fix, a simulated site, a simulated receiver.
// A model (bn250.hpp) decodes into these; the run engine and the simulated world use nothing else
// (devices.hpp: the model table).
#include <cmath>
#include <limits>
#include <string>

namespace hilbench::sensors {

/// A navigation solution as every receiver model reports it (one epoch's messages merged). NaN
/// where the stream is silent.
struct GnssFix {
  std::string time_utc;  // ISO 8601, e.g. 2026-06-01T08:00:01.00Z (date from RMC/ZDA when known)
  double t_s = 0;        // host receipt time on the shared clock
  double lat_deg = std::numeric_limits<double>::quiet_NaN();
  double lon_deg = std::numeric_limits<double>::quiet_NaN();
  double alt_msl_m = std::numeric_limits<double>::quiet_NaN();
  double geoid_sep_m = std::numeric_limits<double>::quiet_NaN();
  double speed_mps = std::numeric_limits<double>::quiet_NaN();
  double course_deg = std::numeric_limits<double>::quiet_NaN();
  int fix_quality = 0;  // GGA quality: 0 none, 1 GPS, 2 DGPS, ...
  int num_sats = 0;
  double hdop = std::numeric_limits<double>::quiet_NaN();
  double pdop = std::numeric_limits<double>::quiet_NaN();
  double vn_mps = std::numeric_limits<double>::quiet_NaN();  // NED velocity (UBX NAV-PVT)
  double ve_mps = std::numeric_limits<double>::quiet_NaN();
  double vd_mps = std::numeric_limits<double>::quiet_NaN();
  double alt_hae_direct_m = std::numeric_limits<double>::quiet_NaN();  // UBX reports HAE itself
  double vdop = std::numeric_limits<double>::quiet_NaN();
  int fix_type = 0;      // GSA / UBX: 1 no fix, 2 2D, 3 3D; 0 not said
  int sats_in_view = 0;  // GSV, summed over the constellations (GP, GL, GA, GB)
  double alt_hae_m() const {
    return std::isfinite(alt_hae_direct_m) ? alt_hae_direct_m : alt_msl_m + geoid_sep_m;
  }
  bool valid() const { return fix_quality > 0; }
};

/// The receiver's errors, as its simulator makes them: the position wanders (first-order
/// Gauss-Markov per axis, correlation time tau_s), the velocity has white noise, and the
/// accuracy estimates it reports (NAV-PVT hAcc/vAcc/sAcc, NAV-SOL pAcc/sAcc, NAV-POSLLH,
/// PUBX,00) are these sigmas.
struct GnssErrors {
  double h_sigma_m = 1.2;         // horizontal position, 1 sigma of the error's length
  double v_sigma_m = 2.0;         // vertical position
  double speed_sigma_mps = 0.05;  // velocity, 1 sigma of the error's length
  double tau_s = 60;
  double t_sigma_ns = 20;  // time (tAcc)
};

struct GnssSite {
  double lat_deg = 39.9906;  // default: a lab roof in Beijing
  double lon_deg = 116.3093;
  double alt_msl_m = 52.0;
  double geoid_sep_m = -9.6;
  std::string date = "2026-06-01";  // UTC date at simulated t = 0
  double start_utc_s = 8 * 3600.0;  // time of day at simulated t = 0 (may pass midnight)
  // A moving receiver: constant velocity from the site (a straight line in the site's local
  // east-north-up frame); all zero for a static site.
  double vn_mps = 0, ve_mps = 0, vu_mps = 0;
  GnssErrors errors;
};

/// A simulated receiver on a pseudo-terminal, speaking its model's protocol (GnssModel::simulate).
class SimulatedGnss {
 public:
  virtual ~SimulatedGnss() = default;
  virtual void start() = 0;
  virtual void stop() = 0;
  /// The pty its driver opens, as it would a /dev/ttyUSB0.
  virtual const std::string& device_path() const = 0;
  /// A receiver that stops sending (a test's fault).
  virtual void inject_dead(bool dead) = 0;
  /// The line speed it talks at now.
  virtual int baud() const = 0;
};

}  // namespace hilbench::sensors
