# One unit whose hard iron (1.4 G) is beyond what the calibration's offset gate takes (issue 30: a
# run that fails only a calibration gate must show a failure in JUnit). short.yaml limits nothing
# that this offset moves out of its range.
magnetometer:
  hard_iron_gauss: [1.1, -0.7, 0.5]
  soft_iron:
    - [1.05, 0.03, -0.02]
    - [0.03, 0.97, 0.01]
    - [-0.02, 0.01, 1.02]
  misalignment_deg: [0.8, -0.5, 1.2]
  noise_gauss: 0.004
  jump_rate: 0.01
  jump_gauss: 0.12
