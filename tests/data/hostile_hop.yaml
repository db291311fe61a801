# A short hop for the hostile-vehicle tests (tests/test_hostile_vehicle.py): take off to
# 1.5 m, hover 2.5 s, land. The attacks start at 1 m.
version: 1
name: hostile_hop
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.7, controller: {name: smc-nn}}
geofence: {max_altitude_m: 10.0, radius_m: 20.0}
items:
  - takeoff: {altitude_m: 1.5}
  - hover: {duration_s: 2.5}
  - land
