version: 1
name: bad
frame: local_enu
items:
  - takeoff: {altitude_m: .inf}
