version: 1
name: bad
frame: global
items:
  - takeoff: {altitude_m: 2.0}
  - goto: {position: [97.0, 8.0, 5.0]}
