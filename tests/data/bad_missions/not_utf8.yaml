version: 1
name: café
frame: local_enu
items:
  - land
