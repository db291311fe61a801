# The thesis step with the true mass 20 % above the nominal one (unknown to the controller),
# the robustness claim of section 5.1.2.
name: step-mass120
description: step (1, 1, 3) m with the mass +20 %, unknown to the controller
mission: step
duration_s: 26.0
lead_s: 1.0
controller: smc-nn
world:
  mass_scale: 1.2
  sensors: ideal
