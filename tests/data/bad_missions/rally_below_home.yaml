version: 1
name: bad
frame: local_ned
rally:
  - [10.0, 0.0, -5.0]
  - [0.0, 10.0, 3.0]
items:
  - takeoff: {altitude_m: 2.0}
