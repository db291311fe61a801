"""autopilot/setpoint.py: the one controller -> SET_ATTITUDE_TARGET step shared by the
daemon and the in-process product loop (pure, hand-checked values)."""

from __future__ import annotations

import math

from conftest import CONFIG

from autopilot.config import load_quad_config
from autopilot.link.codec import SetpointLimits
from autopilot.setpoint import AIRBORNE_ABOVE_M, setpoint_step
from autopilot.thrust import make_adaptive_thrust_map
from autopilot.types import AttitudeCommand, Reference, VehicleState

QUAD = load_quad_config(CONFIG / "quad_thesis.yaml")
LIMITS = SetpointLimits(math.radians(12.0), 0.0, QUAD.airframe.max_thrust_n)


class Fixed:
    """A controller that always commands ``cmd`` (and records its time argument)."""

    def __init__(self, cmd: AttitudeCommand) -> None:
        self.cmd, self.times = cmd, []

    def update(self, t_s, state, ref):
        self.times.append(t_s)
        return self.cmd


def _state(z: float, vz: float = 0.0) -> VehicleState:
    return VehicleState(1.0, (0.0, 0.0, z), (0.0, 0.0, vz), (1.0, 0.0, 0.0, 0.0), (0, 0, 0),
                        (0.0, 0.0, 0.0))  # fmt: skip


def test_thrust_is_normalised_through_the_thrust_map_and_tilt_clamped():
    thrust = make_adaptive_thrust_map(QUAD.airframe)
    weight = QUAD.airframe.mass_kg * QUAD.airframe.gravity_m_s2
    ctrl = Fixed(AttitudeCommand(weight, (math.radians(20.0), 0.0, 0.0)))
    ref = Reference(1.0, (0.0, 0.0, 2.0))
    step = setpoint_step(1.25, ctrl, thrust, LIMITS, _state(2.0), ref, 1250, 2.0)
    assert ctrl.times == [1.25]  # time is the argument, not state.t_s
    assert step.setpoint.time_boot_ms == 1250
    # hover thrust (U1 = m g) maps to the map's hover throttle, to float precision
    assert abs(step.setpoint.thrust_norm - thrust.thrust_norm(weight)) < 1e-12
    assert any(e.startswith("tilt_clamped") for e in step.events)  # 20 deg > 12 deg


def test_the_hover_estimate_learns_only_when_airborne():
    weight = QUAD.airframe.mass_kg * QUAD.airframe.gravity_m_s2
    for height, learns in ((AIRBORNE_ABOVE_M - 0.01, False), (1.0, True)):
        thrust = make_adaptive_thrust_map(QUAD.airframe)
        h0 = thrust.hover_thrust_norm
        # 20 % more thrust than hover while not climbing: the vehicle is heavier than
        # the map thinks, so an airborne estimate must rise
        ctrl = Fixed(AttitudeCommand(1.2 * weight, (0.0, 0.0, 0.0)))
        for k in range(2000):
            t = k * 0.01
            setpoint_step(t, ctrl, thrust, LIMITS, _state(height), Reference(t, (0, 0, 1)),
                          int(t * 1000), height)  # fmt: skip
        assert (thrust.hover_thrust_norm > h0 + 0.01) is learns, (
            height,
            h0,
            thrust.hover_thrust_norm,
        )
