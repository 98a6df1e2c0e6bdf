# Four HMR2300Rs on one RS-485 line (the RS-485 version shares a pair by device ID): the bench
# polls each in turn (*ddP) at the rate the line's baud allows; continuous output would collide.
magnetometer:
  noise_gauss: 0.004
  jump_rate: 0.01
  jump_gauss: 0.12
  format: binary
  rate_hz: 154
  baud: 19200
units:
  - {serial_number: 2300R-01101, bus: fixture, device_id: 1, hard_iron_gauss: [0.12, -0.08, 0.05],
     misalignment_deg: [0.8, -0.5, 1.2]}
  - {serial_number: 2300R-01102, bus: fixture, device_id: 2, hard_iron_gauss: [-0.05, 0.10, -0.02]}
  - {serial_number: 2300R-01103, bus: fixture, device_id: 3, hard_iron_gauss: [0.02, 0.03, 0.15]}
  - {serial_number: 2300R-01104, bus: fixture, device_id: 4, hard_iron_gauss: [0.09, 0.01, -0.06],
     soft_iron: [[1.04, 0.02, 0.0], [0.02, 0.98, 0.01], [0.0, 0.01, 1.01]]}
site:
  lat_deg: 39.9906
  lon_deg: 116.3093
  alt_m: 52.0
  geoid_sep_m: -9.6
  date: 2026-06-01
