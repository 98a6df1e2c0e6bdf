# A few attitudes about two axes, then a long roll spin (tests/peer/bench_owner.py: a run is killed
# or hung up on during the spin and the table must stop).
name: owner-spin
description: attitudes, then roll at 90 deg/s for 20 s
sensors:
  hmr2300r: {format: binary, rate_hz: 154}
  bn250: {rate_hz: 5}
defaults: {rate_dps: 150, accel_dps2: 300}
steps:
  - move: {roll_deg: 0, pitch_deg: 30, yaw_deg: 20}
  - move: {roll_deg: 90, pitch_deg: -30, yaw_deg: 120}
  - rate: {axis: roll, rate_dps: 90, duration_s: 20, accel_dps2: 500}
limits:
  - {name: gnss_fixes, unit: "fixes", low: 1}
