name: bad
steps:
  - move: {roll_deg: 0}
  - hold: {duration_s: 1}
  - move: {pitch: 10}
