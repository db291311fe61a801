# A small square in the global frame (lat, lon, altitude above home), with the
# vehicle's home when flown (no home given here).
version: 1
name: global_square
frame: global
defaults:
  cruise_speed_m_s: 2.0
  acceptance_radius_m: 1.0
  yaw_deg: 0.0
geofence:
  max_altitude_m: 30.0
  radius_m: 100.0
items:
  - takeoff: {altitude_m: 10.0}
  - goto: {position: [47.3980, 8.5456, 10.0]}
  - goto: {position: [47.3980, 8.5460, 12.0], yaw_deg: 90.0}
  - goto: {position: [47.3977, 8.5460, 12.0], speed_m_s: 3.0, hold_s: 5.0}
  - goto: {position: [47.3977, 8.5456, 10.0], yaw_deg: 270.0}
  - land
