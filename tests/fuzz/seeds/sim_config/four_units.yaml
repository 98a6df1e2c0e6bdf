# Four HMR2300Rs on one fixture, each on a serial port of its own; one of them (2300R-00923) has a
# soft-iron distortion beyond what the calibration may take out cleanly and fails alone.
# Every unit takes the keys of a `magnetometer:` section (here the shared defaults) plus its
# serial_number.
magnetometer:
  noise_gauss: 0.004
  jump_rate: 0.01
  jump_gauss: 0.12
  format: binary
  rate_hz: 154
  baud: 19200
units:
  - serial_number: 2300R-00417
    hard_iron_gauss: [0.12, -0.08, 0.05]
    soft_iron: [[1.05, 0.03, -0.02], [0.03, 0.97, 0.01], [-0.02, 0.01, 1.02]]
    misalignment_deg: [0.8, -0.5, 1.2]
  - serial_number: 2300R-00418
    hard_iron_gauss: [-0.05, 0.10, -0.02]
    soft_iron: [[0.98, -0.02, 0.01], [-0.02, 1.03, 0.02], [0.01, 0.02, 0.99]]
    misalignment_deg: [-0.4, 0.6, -0.9]
  - serial_number: 2300R-00419
    hard_iron_gauss: [0.02, 0.03, 0.15]
    soft_iron: [[1.01, 0.00, 0.02], [0.00, 0.99, -0.01], [0.02, -0.01, 1.04]]
    misalignment_deg: [0.3, 0.2, 2.0]
  - serial_number: 2300R-00923
    # Hard iron of 1.4 G: beyond the acceptance limit of 1 G (hard_iron_gauss).
    hard_iron_gauss: [1.1, -0.7, 0.5]
    soft_iron: [[1.05, 0.03, -0.02], [0.03, 0.97, 0.01], [-0.02, 0.01, 1.02]]
    misalignment_deg: [0.5, 0.5, 0.5]
site:
  lat_deg: 39.9906
  lon_deg: 116.3093
  alt_m: 52.0
  geoid_sep_m: -9.6
  date: 2026-06-01
