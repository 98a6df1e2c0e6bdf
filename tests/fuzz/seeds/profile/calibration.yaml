# Lab calibration: a dense, even spread of orientations and long holds.
name: calibration
description: Sphere-covering calibration run for the HMR2300R
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 1}
defaults: {rate_dps: 150, accel_dps2: 300}
steps:
  - move: {roll_deg: 0, pitch_deg: 0, yaw_deg: 0}
  - hold: {duration_s: 2}
  - sphere_coverage: {points: 60, hold_s: 1.0}
limits:
  - {name: cal_residual_rms_pct, unit: "%", high: 2.0}
  - {name: cal_sphere_coverage, unit: "fraction", low: 0.8}
  - {name: mag_samples_lost, unit: "samples", high: 0}
