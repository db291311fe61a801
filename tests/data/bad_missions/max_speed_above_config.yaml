version: 1
name: bad
frame: local_enu
defaults:
  max_speed_m_s: 12.0
items:
  - takeoff: {altitude_m: 2.0}
