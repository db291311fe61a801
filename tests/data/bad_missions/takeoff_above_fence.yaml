version: 1
name: bad
frame: local_enu
geofence: {max_altitude_m: 10, radius_m: 20}
items:
  - takeoff: {altitude_m: 12.0}
