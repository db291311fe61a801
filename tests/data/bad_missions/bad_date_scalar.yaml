version: 1
name: 2020-13-45
frame: local_enu
items:
  - takeoff: {altitude_m: 2.0}
