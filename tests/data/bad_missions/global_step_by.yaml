version: 1
name: bad
frame: global
home: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
items:
  - takeoff: {altitude_m: 2.0}
  - step: {by: [1, 1, 1]}
