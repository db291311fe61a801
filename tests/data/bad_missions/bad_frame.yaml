version: 1
name: bad
frame: local_nue
items:
  - takeoff: {altitude_m: 2.0}
