# Our trajectory command 2 (thesis section 4.2 gives no shape): a fixed 3-D zig-zag,
# a continuous piecewise-linear reference at 0.8 m/s with abrupt direction changes.
# The `track` scenario (config/scenarios/track.yaml) names this file.
version: 1
name: thesis_track
frame: local_enu
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
defaults:
  cruise_speed_m_s: 0.8
  acceptance_radius_m: 0.2
  yaw_deg: 0.0
  controller: {name: smc-nn}
geofence:
  max_altitude_m: 10.0
  box: {east_m: [-5.0, 12.0], north_m: [-5.0, 5.0]}
items:
  - takeoff: {altitude_m: 2.0}
  - hover: {duration_s: 8.0}
  - path:
      speed_m_s: 0.8
      points:
        - [2.0, 1.5, 3.0]
        - [4.0, -1.5, 4.0]
        - [6.0, 1.5, 3.0]
        - [8.0, -1.5, 2.0]
        - [8.0, 1.5, 3.5]
        - [4.0, 0.0, 2.5]
        - [0.0, 0.0, 2.0]
      hold_s: 5.0
  - land
