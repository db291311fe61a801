version: 1
name: bad
frame: local_enu
geofence:
  polygons:
    - {inclusion: true, points: [[-10, -10], [10, -10], [10, 10], [-10, 10]]}
  circles:
    - {inclusion: false, center: [5, 5], radius_m: 2}
items:
  - takeoff: {altitude_m: 2.0}
  - goto: {position: [5, 6, 2]}
  - goto: {position: [12, 0, 2]}
  - land
