version: 1
name: bad
frame: local_enu
defaults:
  cruise_speed_m_s: 3.0
  max_speed_m_s: 2.0
items:
  - takeoff: {altitude_m: 2.0}
