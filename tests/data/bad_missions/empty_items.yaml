version: 1
name: bad
frame: local_enu
items: []
