# A short step mission for the fault-injection campaign (tests/test_fault_campaign.py):
# the thesis step (config/missions/step.yaml) with shorter holds, so that each faulty
# flight costs a few seconds. Hover at (0, 0, 2), jump by (+1, +1, +1) m, hold 7 s, land.
# The fence is tight enough that an unstable height loop leaves it.
version: 1
name: fault_step
frame: local_enu
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
defaults:
  cruise_speed_m_s: 1.0
  climb_speed_m_s: 1.0
  land_speed_m_s: 1.0
  acceptance_radius_m: 0.2
  yaw_deg: 0.0
  controller: {name: smc-nn}
geofence:
  max_altitude_m: 5.0
  radius_m: 5.0
items:
  - takeoff: {altitude_m: 2.0}
  - hover: {duration_s: 2.0}
  - step: {by: [1.0, 1.0, 1.0], yaw_deg: 0.0, hold_s: 7.0}
  - land
