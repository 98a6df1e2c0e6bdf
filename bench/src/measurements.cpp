#include "hilbench/bench/measurements.hpp"

#include "hilbench/core/lookup.hpp"

#include <algorithm>

namespace hilbench::bench {

namespace {
constexpr std::string_view kHold = "a hold (the table still)", kSpin = "a roll rate step",
                           kPath = "a moving receiver", kVerify = "--verify-with";
constexpr MeasurementInfo both(std::string_view name, std::string_view unit,
                               std::string_view description, std::string_view needs = {}) {
  return {name, unit, description, true, true, needs};
}
constexpr MeasurementInfo sim_only(std::string_view name, std::string_view unit,
                                   std::string_view description, std::string_view needs) {
  return {name, unit, description, true, false, needs};
}
}  // namespace

const std::vector<MeasurementInfo>& measurement_registry() {
  static const std::vector<MeasurementInfo> registry = {
      both("mag_mae_raw_pct", "%",
           "mean absolute error of the calibrated, unfiltered field per axis against the field the "
           "truth attitude implies, % of |B| (the paper's 2.3661 %)"),
      both("mag_mae_filtered_pct", "%",
           "the same after the Kalman filter (\"current\" model; the paper's 0.5926 %)"),
      both("filter_improvement", "x", "raw MAE divided by filtered MAE"),
      both("field_norm_mae_filtered_pct", "%",
           "mean absolute error of the filtered |B| against the model's"),
      both("roll_rms_raw_deg", "deg",
           "roll from the field (eq 3) against truth, RMS, before the filter"),
      both("roll_rms_filtered_deg", "deg",
           "roll from the field (eq 3) against truth, RMS, after the filter"),
      both("cal_residual_rms_pct", "%", "RMS residual of the best calibration fit, % of |B|"),
      both("cal_sphere_coverage", "fraction",
           "fraction of the 48 equal-area cells of the sphere the samples hit"),
      both("hard_iron_gauss", "gauss", "magnitude of the fitted hard-iron offset"),
      both("misalignment_max_deg", "deg", "largest angle between a sensor axis and the table's"),
      both("mag_rate_hz", "Hz", "samples per second received from the magnetometer"),
      both("mag_dropped_bytes", "bytes",
           "bytes the decoder could not place in a frame (resynchronised)"),
      both("mag_samples", "samples", "samples decoded"),
      both("mag_samples_lost", "samples",
           "places on the sensor's sample grid between its first and last sample with no sample "
           "received (lost on the line, torn, or failing their checks)"),
      both("filter_rejected", "samples",
           "samples the filter rejected as jump points (innovation gate)"),
      both("filter_nis_mean", "",
           "mean normalised innovation squared (about 1 when the model is honest)"),
      both("filter_nees_mean", "",
           "mean normalised estimation error squared against truth (about 1)"),
      both("gnss_fixes", "fixes", "valid GNSS fixes (the site of the reference field)"),
      both("mag_latency_ms", "ms",
           "how much later the magnetometer stamps what the table did (timing health)"),
      both("mag_rx_jitter_ms", "ms",
           "spread of receipt times around the sensor's sample grid (timing health)"),
      both("heading_error_raw_deg", "deg",
           "a compass's heading from the field as the sensor sent it (tilt from truth) against "
           "the reference field's, RMS over the samples at holds",
           kHold),
      both("heading_error_cal_deg", "deg",
           "the same from the calibrated field: the heading error the calibration leaves", kHold),
      both("heading_error_raw_max_deg", "deg", "the largest heading error at a hold, field as sent",
           kHold),
      both("heading_error_cal_max_deg", "deg",
           "the largest heading error at a hold, calibrated field", kHold),
      both("spin_rate_error_pct", "%",
           "roll spin rate from the field's y-z phase (eqs 4-6) against the table's, % of it, "
           "signed; "
           "the worst rate step",
           kSpin),
      both("spin_roll_rms_deg", "deg",
           "roll from the field (eq 3), filtered, against truth during the spins", kSpin),
      sim_only("path_pitch_error_deg", "deg",
               "flight-path pitch from the receiver's velocity (eq 2) against the simulated path, "
               "signed; "
               "the worst fix",
               kPath),
      sim_only("heading_error_deg", "deg",
               "heading from the receiver's velocity (eq 2) against the simulated path, signed; "
               "the worst "
               "fix",
               kPath),
      both("verify_residual_rms_pct", "%",
           "second pass: RMS vector residual of the given calibration against truth, % of |B|",
           kVerify),
      both("verify_norm_error_rms_pct", "%",
           "second pass: RMS |B| error of the given calibration, % of |B|", kVerify),
  };
  return registry;
}

const MeasurementInfo* find_measurement(std::string_view name) {
  for (const auto& m : measurement_registry())
    if (m.name == name) return &m;
  return nullptr;
}

std::string nearest_measurement(std::string_view name) {
  std::vector<std::string_view> names;
  for (const auto& m : measurement_registry()) names.push_back(m.name);
  return core::nearest_name(name, names);
}

std::string availability_text(const MeasurementInfo& m) {
  std::string s = m.simulated && m.hardware ? "simulated and hardware runs"
                  : m.simulated             ? "simulated runs only"
                                            : "hardware runs only";
  if (!m.needs.empty()) s += ", with " + std::string(m.needs);
  return s;
}

}  // namespace hilbench::bench
