# Thesis trajectory command 1 (section 4.1, Table 4.3): from hover, an exact jump by
# (+1, +1, +3) m with psi = 0, then hold. Perfect state, no disturbance.
name: step
description: thesis trajectory command 1 -- step (1, 1, 3) m from hover, Table 4.3
mission: step                 # config/missions/step.yaml (hover at (0, 0, 2), then the step)
duration_s: 26.0              # 1 s of hover before the step, then its 25 s hold
lead_s: 1.0
controller: smc-nn
control_rate_hz: 1000.0
world:
  sensors: ideal
