# The records tests' profile: a few simulated seconds, a calibration and two limits (tests/records).
name: tiny
description: records tests - eight sphere points, one calibration
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 5}
defaults: {rate_dps: 200, accel_dps2: 400}
steps:
  - sphere_coverage: {points: 8, hold_s: 0.2}
limits:
  - {name: cal_residual_rms_pct, unit: "%", high: 2.0}
  - {name: gnss_fixes, unit: "fixes", low: 1}
