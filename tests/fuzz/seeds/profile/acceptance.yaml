# Production acceptance: orientations covering the sphere (calibration), then a roll sinusoid
# (the paper's spinning case) on which the filter is judged against the table's truth.
name: acceptance
description: HMR2300R acceptance on the 3-axis table, sphere coverage + roll sine
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 1}
defaults: {rate_dps: 150, accel_dps2: 300}
steps:
  - move: {roll_deg: 0, pitch_deg: 0, yaw_deg: 0}
  - hold: {duration_s: 2}
  - sphere_coverage: {points: 24, hold_s: 0.4}
  - move: {roll_deg: 0, pitch_deg: 20, yaw_deg: 45}
  - sine: {axis: roll, amplitude_deg: 60, frequency_hz: 0.5, duration_s: 12}
  - hold: {duration_s: 1}
limits:
  - {name: mag_mae_filtered_pct, unit: "%", high: 1.5, marginal: 0.2}
  - {name: filter_improvement, unit: "x", low: 1.5}
  - {name: cal_residual_rms_pct, unit: "%", high: 2.0}
  - {name: cal_sphere_coverage, unit: "fraction", low: 0.7}
  - {name: roll_rms_filtered_deg, unit: "deg", high: 1.5}
  - {name: hard_iron_gauss, unit: "gauss", high: 1.0}
  - {name: mag_rate_hz, unit: "Hz", low: 150, high: 158}
  - {name: mag_samples_lost, unit: "samples", high: 0}
  - {name: gnss_fixes, unit: "fixes", low: 5}
