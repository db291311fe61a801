# Survey-style lawnmower over a 12 m x 10 m field at 5 m, in MAVLink's local NED frame
# (north, east, down [m] from home; yaw_deg is a compass heading here).
version: 1
name: survey_lawnmower
frame: local_ned
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
defaults:
  cruise_speed_m_s: 1.5
  acceptance_radius_m: 0.5
  yaw_deg: 0.0              # facing north
geofence:
  max_altitude_m: 15.0
  radius_m: 30.0
items:
  - takeoff: {altitude_m: 5.0}
  - goto: {position: [0.0, 0.0, -5.0], hold_s: 2.0}
  - path:
      points:
        - [10.0, 0.0, -5.0]
        - [10.0, 3.0, -5.0]
        - [0.0, 3.0, -5.0]
        - [0.0, 6.0, -5.0]
        - [10.0, 6.0, -5.0]
        - [10.0, 9.0, -5.0]
        - [0.0, 9.0, -5.0]
        - [0.0, 12.0, -5.0]
        - [10.0, 12.0, -5.0]
  - goto: {position: [5.0, 6.0, -8.0], speed_m_s: 2.0, yaw_deg: 90.0, hold_s: 3.0}
  - rtl
