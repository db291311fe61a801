version: 1
name: bad
frame: local_enu
geofence: {}
items:
  - takeoff: {altitude_m: 2.0}
