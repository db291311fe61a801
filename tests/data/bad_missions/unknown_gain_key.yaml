version: 1
name: bad
frame: local_enu
defaults:
  controller:
    name: smc-nn
    gains: {smc.x.alpah: 0.3, nn.gamma: 1.0, smc.x.alpha.more: 2.0}
items:
  - takeoff: {altitude_m: 2.0}
