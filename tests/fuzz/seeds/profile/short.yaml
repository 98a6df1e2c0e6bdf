# A short profile for the end-to-end test: sphere coverage and a brief roll sine.
name: short
description: end-to-end integration test profile
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 5}
defaults: {rate_dps: 200, accel_dps2: 400}
steps:
  - sphere_coverage: {points: 16, hold_s: 0.3}
  - move: {roll_deg: 0, pitch_deg: 20, yaw_deg: 45}
  - sine: {axis: roll, amplitude_deg: 45, frequency_hz: 0.5, duration_s: 4}
limits:
  - {name: cal_residual_rms_pct, unit: "%", high: 2.0}
  - {name: mag_samples_lost, unit: "samples", high: 0}
  - {name: gnss_fixes, unit: "fixes", low: 3}
  - {name: mag_mae_filtered_pct, unit: "%", high: 2.0}
