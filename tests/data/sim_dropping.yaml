# The default world with a noisy line to the magnetometer: one frame in 200 arrives garbled (its CR
# lost), so that sample never arrives. A run with a mag_samples_lost limit of 0 must fail on it, on
# the hardware path (sim bench) as in a simulated run (tests/peer/hardware_profiles.py).
magnetometer:
  hard_iron_gauss: [0.12, -0.08, 0.05]
  soft_iron:
    - [1.05, 0.03, -0.02]
    - [0.03, 0.97, 0.01]
    - [-0.02, 0.01, 1.02]
  misalignment_deg: [0.8, -0.5, 1.2]
  frame_error_rate: 0.005
