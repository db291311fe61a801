version: 1
name: bad
frame: local_enu
items:
  - goto: {position: [1, 1, 2]}
  - land
