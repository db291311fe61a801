version: 1
name: bad
frame: local_enu
geofence:
  max_altitude_m: 10
  radius_m: 20
  box: {east_m: [-5, 5], north_m: [-5, 5]}
items:
  - takeoff: {altitude_m: 2.0}
