version: 1
name: bad
frame: local_enu
defaults:
  controller: {name: lqr}
items:
  - takeoff: {altitude_m: 2.0}
