version: 1
name: bad
frame: local_enu
items:
  - takeoff: {altitude_m: 2.0}
  - step: {by: [1, 1, 1], to: [1, 1, 3]}
