version: 1
name: bad
frame: global
home: {lat_deg: 45.4671, lon_deg: -73.7578, alt_m: null}
items:
  - takeoff: {altitude_m: 5.0}
  - command: {id: 31000, params: [0, 0, 0, 0, 0, 0, 0]}
  - command: {id: 93, params: [-1, 12, 0, 0, 0, 0, 0]}
  - command: {id: 201, params: [7, 0, 0, 0, 0, 0, 0]}
  - command: {id: 195, params: [0, 0, 0, 0, 95.0, -73.7578, 2]}
  - command: {id: 206, params: [5, 0, 1]}
  - land
