version: 1
name: bad
frame: local_enu
items:
  - takeoff: {altitude_m: 2.0}
    goto: {position: [1, 1, 2]}
