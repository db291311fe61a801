version: 1
name: bad
frame: local_enu
geofence:
  max_altitude_m: 10
  box: {east_m: [-5, 5], north_m: [-5, 5]}
items:
  - takeoff: {altitude_m: 2.0}
  - path:
      points:
        - [1, 1, 2]
        - [1, 7, 2]
