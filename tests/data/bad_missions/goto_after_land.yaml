version: 1
name: bad
frame: local_enu
items:
  - takeoff: {altitude_m: 2.0}
  - land
  - hover: {duration_s: 2}
