"""PX4 v1.14 control allocation for rotors: effectiveness matrix, normalised pseudo-inverse,
sequential desaturation and the THR_MDL_FAC thrust curve (pure).

Written from PX4's ``ActuatorEffectivenessRotors``, ``ControlAllocationPseudoInverse`` and
``ControlAllocationSequentialDesaturation`` (v1.14):

* **effectiveness** ``B`` (6 x n, rows roll, pitch, yaw torque, thrust x, y, z; body FRD):
  rotor i with position p, thrust axis a, coefficients CT, KM contributes
  ``moment = CT (p x a) - CT KM a`` and ``thrust = CT a``;
* **mix** = pseudo-inverse of B, normalised as PX4 does for multirotors: the roll and
  pitch columns by ``max(sqrt(|col|^2 / (n_nonzero / 2)))`` of the two, the yaw column by
  its largest entry, each thrust column by the mean magnitude of its non-zero entries;
  entries below 1e-3 are zeroed. So for a symmetric quad, thrust 1 commands every motor
  to 1 and a normalised torque of 1 moves each motor by +-1;
* **desaturation** (``MC_AIRMODE`` 0, the default): mix roll, pitch and thrust; remove
  saturation by *lowering* thrust only (never raising it), then by scaling roll, then
  pitch; then add yaw and desaturate with yaw alone (against an upper limit raised by
  ``MINIMUM_YAW_MARGIN``), and finally lower thrust again.
  Yaw therefore gives way first. ``MC_AIRMODE`` 1 lets thrust move both ways for roll and
  pitch, 2 also mixes yaw before the thrust desaturation. Each desaturation step applies
  the gain that best removes the violation, then half of a second one (PX4's rule), and
  skips actuators whose entry in the direction is below 0.2;
* the result is clipped to [0, 1]; the **unallocated** control (setpoint minus what the
  clipped motors produce, in normalised units) tells the rate loop which axes saturated;
* **thrust curve** (``THR_MDL_FAC`` f, PX4's ``FunctionMotors``): PX4 assumes
  ``rel_thrust = f u^2 + (1 - f) u`` and outputs u solving it for the allocated thrust.

Inputs are normalised: torque (roll, pitch, yaw) [-1, 1]-ish, thrust [0, 1] along -z.
Outputs: motor commands [0, 1] in output order (the order of ``rotors``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.types import Vec3
from sitl_plant.px4_model.params import InnerLoopParams, Rotor

#: PX4: actuators with a smaller entry in a desaturation direction are not used for it.
DESAT_MIN_ENTRY = 0.2
#: PX4 v1.14 ``MINIMUM_YAW_MARGIN``: yaw may desaturate against 1.15 (some yaw at full
#: thrust); the thrust reduction that follows brings the motors back to 1.
MINIMUM_YAW_MARGIN = 0.15


@dataclass(frozen=True, slots=True)
class AllocationResult:
    """One allocation.

    Attributes
    ----------
    motors : tuple[float, ...]
        Motor commands [0, 1], output order (after the thrust curve).
    actuator_sp : tuple[float, ...]
        Allocated relative thrust per rotor [0, 1], before the thrust curve.
    unallocated_torque : Vec3
        Torque setpoint minus allocated torque (normalised, FRD).
    unallocated_thrust : float
        Thrust setpoint minus allocated thrust (normalised, positive up).
    torque_achieved : bool
        |unallocated torque|^2 < 1e-6 (PX4's ``torque_setpoint_achieved``).
    """

    motors: tuple[float, ...]
    actuator_sp: tuple[float, ...]
    unallocated_torque: Vec3
    unallocated_thrust: float
    torque_achieved: bool


def effectiveness_matrix(rotors: tuple[Rotor, ...]) -> np.ndarray:
    """B (6 x n): rows (Mx, My, Mz, Fx, Fy, Fz), body FRD, PX4's rotor model."""
    b = np.zeros((6, len(rotors)))
    for i, r in enumerate(rotors):
        ax = np.asarray(r.axis_frd, dtype=float)
        n = np.linalg.norm(ax)
        if n < 1e-9:
            raise ValueError(f"CA_ROTOR{i}: zero thrust axis")
        ax = ax / n
        p = np.asarray(r.position_frd_m, dtype=float)
        b[0:3, i] = r.ct * np.cross(p, ax) - r.ct * r.km * ax
        b[3:6, i] = r.ct * ax
    return b


def normalised_mix(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mix n x 6, scale 6): PX4's normalised pseudo-inverse of ``b``."""
    mix = np.linalg.pinv(b)
    scale = np.ones(6)
    nz_r = int(np.sum(np.abs(mix[:, 0]) > 1e-3))
    nz_p = int(np.sum(np.abs(mix[:, 1]) > 1e-3))
    s_r = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (nz_r / 2.0)) if nz_r else 1.0
    s_p = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (nz_p / 2.0)) if nz_p else 1.0
    scale[0] = scale[1] = max(s_r, s_p)
    scale[2] = float(np.max(mix[:, 2]))
    for axis in (5, 4, 3):  # z first: x and y fall back to z's scale
        col = np.abs(mix[:, axis])
        nz = int(np.sum(col > np.finfo(np.float32).eps))
        scale[axis] = float(np.sum(col)) / nz if nz else scale[5]
    for j in range(6):
        if scale[j] > np.finfo(np.float32).eps:
            mix[:, j] /= scale[j]
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix, scale


class ControlAllocator:
    """PX4's sequential-desaturation allocator for a rotor set (see the module docstring).

    Parameters
    ----------
    params : InnerLoopParams
        Rotor geometry (CA_ROTOR*), MC_AIRMODE, THR_MDL_FAC.

    normalize : bool
        PX4's normalisation of the pseudo-inverse (True, as PX4 multirotors run it);
        False keeps the plain pseudo-inverse (PX4's unit tests use that).
    """

    __slots__ = ("n", "b", "scale", "mix", "_cols", "_brows", "airmode", "thr_fac", "_umax")

    def __init__(self, params: InnerLoopParams, normalize: bool = True):
        self.n = len(params.rotors)
        self.b = effectiveness_matrix(params.rotors)
        if normalize:
            self.mix, self.scale = normalised_mix(self.b)
        else:
            self.mix, self.scale = np.linalg.pinv(self.b), np.ones(6)
        self._umax = 1.0
        self.airmode = params.mc_airmode
        self.thr_fac = params.thr_mdl_fac
        # plain-float copies for the per-step arithmetic
        self._cols = [tuple(float(v) for v in self.mix[:, j]) for j in range(6)]
        bs = self.b * self.scale[:, None]  # allocated control = (B u) .* scale
        self._brows = [tuple(float(v) for v in bs[j]) for j in range(6)]

    # ------------------------------------------------------------------ steps
    def _gain(self, vec: tuple[float, ...], sp: list[float]) -> float:
        k_min = 0.0
        k_max = 0.0
        umax = self._umax
        for i in range(self.n):
            v = vec[i]
            if abs(v) < DESAT_MIN_ENTRY:
                continue
            u = sp[i]
            if u < 0.0:
                k = -u / v
                k_min = k if k < k_min else k_min
                k_max = k if k > k_max else k_max
            if u > umax:
                k = (umax - u) / v
                k_min = k if k < k_min else k_min
                k_max = k if k > k_max else k_max
        return k_min + k_max

    def _desaturate(self, sp: list[float], vec: tuple[float, ...], increase_only: bool) -> None:
        g = self._gain(vec, sp)
        if g == 0.0 or (increase_only and g < 0.0):
            return  # nothing to remove along vec (the second gain would be 0 too)
        for i in range(self.n):
            sp[i] += g * vec[i]
        g = 0.5 * self._gain(vec, sp)
        for i in range(self.n):
            sp[i] += g * vec[i]

    def allocate(self, torque: Vec3, thrust: float) -> AllocationResult:
        """Motor commands for a normalised torque (FRD) and collective thrust [0, 1]."""
        cr, cp, cy, _cx, _cyf, cz = self._cols
        r, p, y = torque
        tz = -thrust  # thrust along body -z
        n = self.n
        sp = [cr[i] * r + cp[i] * p + cz[i] * tz for i in range(n)]
        if self.airmode == 2:
            for i in range(n):
                sp[i] += cy[i] * y
            self._desaturate(sp, cz, False)
            self._desaturate(sp, cy, False)
        else:
            if self.airmode == 1:
                self._desaturate(sp, cz, False)
            else:
                self._desaturate(sp, cz, True)  # only reduce thrust
                self._desaturate(sp, cr, False)
                self._desaturate(sp, cp, False)
            for i in range(n):  # yaw, mixed on its own
                sp[i] += cy[i] * y
            self._umax = 1.0 + MINIMUM_YAW_MARGIN
            self._desaturate(sp, cy, False)
            self._umax = 1.0
            self._desaturate(sp, cz, True)
        u = [0.0 if not math.isfinite(v) else (0.0 if v < 0.0 else min(v, 1.0)) for v in sp]
        br = self._brows
        alloc = [sum(br[j][i] * u[i] for i in range(n)) for j in (0, 1, 2, 5)]
        un = (r - alloc[0], p - alloc[1], y - alloc[2])
        un_t = thrust + alloc[3]
        achieved = un[0] * un[0] + un[1] * un[1] + un[2] * un[2] < 1e-6
        motors = tuple(self.thrust_curve(v) for v in u)
        return AllocationResult(motors, tuple(u), un, un_t, achieved)

    def thrust_curve(self, rel_thrust: float) -> float:
        """Motor command for a relative thrust under PX4's THR_MDL_FAC model."""
        f = self.thr_fac
        if f <= 0.0 or rel_thrust <= 0.0:
            return rel_thrust
        b = 1.0 - f
        # solve f u^2 + b u = rel_thrust for u >= 0
        return -b / (2.0 * f) + math.sqrt(b * b / (4.0 * f * f) + rel_thrust / f)
