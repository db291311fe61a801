# The thesis step with a 2 N gust along +x lasting 1 s at t = 10 s (simulation time;
# the step itself is at t = 1 s, so the gust hits 9 s after it, once settled).
name: step-gust
description: step (1, 1, 3) m with a 2 N gust along +x for 1 s at t = 10 s
mission: step
duration_s: 26.0
lead_s: 1.0
controller: smc-nn
world:
  gusts:
    - {start_s: 10.0, duration_s: 1.0, force_enu_n: [2.0, 0.0, 0.0]}
  sensors: ideal
