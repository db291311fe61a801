# A short hop in the local frame with no home of its own: `autopilot mission upload`
# places it at the vehicle's HOME_POSITION (take off 3 m, 4 m east, hold, land), so it
# flies where the vehicle is, in AUTO.MISSION or offboard.
version: 1
name: local_hop
frame: local_enu            # x east, y north, z up [m] from the vehicle's home
defaults:
  cruise_speed_m_s: 2.0
  climb_speed_m_s: 1.0
  land_speed_m_s: 0.7
  acceptance_radius_m: 0.5
  yaw_deg: 90.0             # psi = 90 deg: body x along north
geofence:
  max_altitude_m: 10.0
  radius_m: 20.0
items:
  - takeoff: {altitude_m: 3.0}
  - goto: {position: [4.0, 0.0, 3.0], hold_s: 2.0}
  - land
