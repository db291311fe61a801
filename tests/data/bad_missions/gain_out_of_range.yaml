version: 1
name: bad
frame: local_enu
defaults:
  controller:
    name: smc
    gains:
      smc.z.beta: -1.0
      limits.tilt_max_deg: 85.0
      extra_gains.se3.kp_x: 4.0
items:
  - takeoff: {altitude_m: 2.0}
