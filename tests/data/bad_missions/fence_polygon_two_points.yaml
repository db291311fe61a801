version: 1
name: bad
frame: local_enu
geofence:
  polygons:
    - {inclusion: true, points: [[0, 0], [10, 0]]}
  circles:
    - {inclusion: maybe, center: [0, 0], radius_m: 5}
items:
  - takeoff: {altitude_m: 2.0}
