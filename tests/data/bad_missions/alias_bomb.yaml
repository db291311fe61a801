version: 1
name: bad
frame: local_enu
defaults: &d {cruise_speed_m_s: 1.0}
geofence: *d
items:
  - takeoff: {altitude_m: 2.0}
