version: 1
name: bad
frame: global
home: {lat_deg: 47.0, lon: 8.0}
items:
  - takeoff: {altitude_m: 2.0}
