version: 1
name: many
frame: local_enu
geofence: {max_altitude_m: 8, radius_m: 10}
items:
  - goto: {position: [1, 1, 2], speed_m_s: 9}
  - hover: {duration_s: -2}
  - goto: {position: [12, 0, 9], yaw: 90}
  - path: {points: [[1, 1, 2], [1, 1, 20]]}
