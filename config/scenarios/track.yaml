# Our trajectory command 2 (section 4.2): the fixed piecewise-linear 3-D zig-zag of
# config/missions/track.yaml at 0.8 m/s, with abrupt direction changes, then a 5 s hold.
name: track
description: trajectory command 2 -- piecewise-linear zig-zag at 0.8 m/s (our fixed path)
mission: track
duration_s: 38.2              # 1 s hover + 32.1 s of path + its 5 s hold
lead_s: 1.0
controller: smc-nn
control_rate_hz: 1000.0
world:
  sensors: ideal
