"""The thesis's published figures, in one place (Table 4.3, step to (1, 1, 3) m, 0.02 m).

Used by ``sitl-plant sim/compare`` and ``autopilot demo`` to print our numbers beside
the thesis's. Per controller name: metric -> (x, y, z).
"""

from __future__ import annotations

#: Table 4.3: reaching (= settling) time [s], overshoot [%], steady-state error [m].
TABLE_4_3: dict[str, dict[str, tuple[float, float, float]]] = {
    "smc-nn": {
        "reach_s": (4.750, 4.328, 3.240),
        "overshoot_pct": (1.4, 2.1, 0.47),
        "sse_m": (0.002, 0.002, 0.014),
    },
    "smc": {
        "reach_s": (16.070, 23.367, 3.310),
        "overshoot_pct": (0.0, 0.0, 0.47),
        "sse_m": (0.002, 0.008, 0.014),
    },
}
