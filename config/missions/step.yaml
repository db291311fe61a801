# Thesis trajectory command 1 (section 4.1): from hover, an exact instantaneous setpoint
# jump by (+1, +1, +3) m, psi = 0, then hold. Metrics are measured from the step onset
# relative to the hover point held just before it (here (0, 0, 2) m ENU).
version: 1
name: thesis_step
frame: local_enu            # thesis frame: x east, y north, z up [m] from home
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
defaults:
  cruise_speed_m_s: 1.0
  climb_speed_m_s: 1.0
  land_speed_m_s: 0.5
  acceptance_radius_m: 0.2
  yaw_deg: 0.0              # psi = 0: body x along east
  controller: {name: smc-nn}
geofence:
  max_altitude_m: 10.0
  radius_m: 20.0
items:
  - takeoff: {altitude_m: 2.0}
  - hover: {duration_s: 10.0}          # settle at (0, 0, 2)
  - step: {by: [1.0, 1.0, 3.0], yaw_deg: 0.0, hold_s: 25.0}   # -> (1, 1, 5)
  - land
