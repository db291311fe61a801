# The thesis step under a constant 1 N force along +x (east) from t = 0.
name: step-wind
description: step (1, 1, 3) m with a constant 1 N wind force along +x from t = 0
mission: step
duration_s: 26.0
lead_s: 1.0
controller: smc-nn
world:
  wind_force_enu_n: [1.0, 0.0, 0.0]
  sensors: ideal
