# Simulated world of `hilbench run --sim` (and the demo). Units are in the key names.
magnetometer:
  # Hard iron (gauss) and soft iron (dimensionless, sensor frame): what the calibration must remove.
  hard_iron_gauss: [0.12, -0.08, 0.05]
  soft_iron:
    - [1.05, 0.03, -0.02]
    - [0.03, 0.97, 0.01]
    - [-0.02, 0.01, 1.02]
  misalignment_deg: [0.8, -0.5, 1.2]   # sensor on the table: roll, pitch, yaw
  noise_gauss: 0.004                   # white noise per axis (1 sigma)
  jump_rate: 0.01                      # fraction of samples that are jump points
  jump_gauss: 0.12                     # size of a jump
  format: binary                       # stored settings the simulated unit powers up with
  rate_hz: 154
  baud: 19200                          # 9600 is the factory default: the driver finds either
site:                                  # where the simulated BN-250 says it is
  lat_deg: 39.9906
  lon_deg: 116.3093
  alt_m: 52.0
  geoid_sep_m: -9.6
  date: 2026-06-01
turntable:
  roll:  {min_deg: -180, max_deg: 180, continuous: true,  max_rate_dps: 300, max_accel_dps2: 600}
  pitch: {min_deg: -90,  max_deg: 90,  continuous: false, max_rate_dps: 200, max_accel_dps2: 400}
  yaw:   {min_deg: -180, max_deg: 180, continuous: true,  max_rate_dps: 200, max_accel_dps2: 400}
