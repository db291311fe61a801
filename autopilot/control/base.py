"""The one controller contract, as in Crazyflie's controller table.

Every controller is a pure object: ``update(t_s, state, reference) -> output`` plus
``reset()``. No sockets, no clock, no logging. Gains and adaptive state (alpha,
integrators, filters) live on the instance, so tests can create fresh ones.

Two layers:

* a :class:`PositionController` turns a position :class:`Reference` into an
  :class:`AttitudeCommand` (U1 and phi_d, theta_d, psi_d) -- this is what the offboard
  daemon sends to PX4 as SET_ATTITUDE_TARGET;
* an :class:`AttitudeController` turns an :class:`AttitudeCommand` into a
  :class:`TorqueCommand` (U1..U4) -- used in-process and by the virtual Pixhawk.

:class:`Cascade` chains the two; the mixer (``allocation.py``) is never inside a
controller, because the mixer owns the airframe.
"""

from __future__ import annotations

from typing import Protocol

from autopilot.types import AttitudeCommand, ControlOutput, Reference, TorqueCommand, VehicleState


class PositionController(Protocol):
    """Outer loop: position reference -> thrust + attitude reference."""

    def update(self, t_s: float, state: VehicleState, reference: Reference) -> AttitudeCommand:
        """One step at time ``t_s`` [s]; must be finite or return ``valid=False``."""
        ...

    def reset(self) -> None:
        """Forget adaptive state (alpha, integrators, filters)."""
        ...

    def internals(self) -> dict[str, float]:
        """Named scalars from the last update, for logs and plots."""
        ...


class AttitudeController(Protocol):
    """Inner loop: attitude reference -> thrust + body torques."""

    def update(self, t_s: float, state: VehicleState, command: AttitudeCommand) -> TorqueCommand:
        """One step at time ``t_s`` [s]."""
        ...

    def reset(self) -> None:
        """Forget internal state."""
        ...


class Cascade:
    """Position loop followed by attitude loop; the full controller of Fig. 3.1."""

    def __init__(self, name: str, position: PositionController, attitude: AttitudeController):
        self.name = name
        self.position = position
        self.attitude = attitude

    def update(self, t_s: float, state: VehicleState, reference: Reference) -> ControlOutput:
        """Run both loops at ``t_s`` [s]."""
        att = self.position.update(t_s, state, reference)
        torque = self.attitude.update(t_s, state, att)
        return ControlOutput(att, torque, self.position.internals())

    def reset(self) -> None:
        """Reset both loops."""
        self.position.reset()
        self.attitude.reset()
