"""Boot: the vehicle publishes no attitude it does not have.

Before the first HIL_STATE_QUATERNION (``--ground-truth``) or estimator output, the
vehicle's state is a placeholder (identity FLU->ENU, i.e. NED yaw 90 deg); PX4 streams no
attitude before its estimator publishes one, so neither may we. The plant faces a
heading other than the placeholder's, so a published placeholder shows as a yaw jump.
"""

from __future__ import annotations

import itertools
import math

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.frames import yaw_ned_to_enu
from sitl_plant import dynamics as dyn
from sitl_plant.vehicle.runner import _drop_frames
from sitl_plant.vehicle.telemetry import STATE_MSGS, TelemetryBuilder
from tests.test_vehicle_helpers import Flight, Gcs, make_vehicle
from tests.test_vehicle_telemetry import _snap as snapshot


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _yaw_deg(m) -> float:
    if m.get_type() == "ATTITUDE":
        return math.degrees(m.yaw)
    w, x, y, z = m.q1, m.q2, m.q3, m.q4
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@pytest.mark.parametrize(
    ("ground_truth", "sensors"), [(True, "ideal"), (False, "default")], ids=["truth", "estimator"]
)
@pytest.mark.parametrize("heading_deg", [0.0, -135.0])
def test_reported_yaw_never_jumps_from_the_first_attitude_message(
    ground_truth, sensors, heading_deg
):
    vp = make_vehicle(ground_truth=ground_truth)
    handle_hil = vp.handle_hil
    n_rx = [0]

    def late_truth(data: bytes, stream: bool = False) -> list[bytes]:
        # the first HIL_STATE_QUATERNIONs go missing (over UDP the plant's first datagram
        # can precede the vehicle's socket; the next truth is one state period later)
        n_rx[0] += 1
        if n_rx[0] <= 10:
            data, _ = _drop_frames(data, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
        return handle_hil(data, stream)

    vp.handle_hil = late_truth  # type: ignore[method-assign]
    f = Flight(vp, sensors=sensors)
    # `sitl-plant run --initial-heading-deg H`: the plant faces NED heading H
    f.plant.state = dyn.initial_state(
        (0.0, 0.0, 0.0), yaw_ned_to_enu(math.radians(heading_deg)), params=f.params
    )
    gcs = Gcs(vp)
    seen: dict[str, list[tuple[int, float]]] = {"ATTITUDE": [], "ATTITUDE_QUATERNION": []}

    def hook(f: Flight) -> None:
        for m in gcs.poll():
            if m.get_type() in seen:
                seen[m.get_type()].append((m.time_boot_ms, _yaw_deg(m)))

    f.hooks.append(hook)
    f.run_until(None, 3.0)
    for name, yaws in seen.items():
        assert len(yaws) > 50, name
        assert yaws[0][0] <= 100, (name, yaws[0])  # streams from (almost) the first frame
        assert abs(_wrap_deg(yaws[0][1] - heading_deg)) < 3.0, (name, yaws[0])
        steps = [abs(_wrap_deg(b[1] - a[1])) for a, b in itertools.pairwise(yaws)]
        assert max(steps) < 3.0, (name, max(steps))


def test_state_messages_are_not_built_before_the_state_is_known():
    b = TelemetryBuilder(M.MAVLink(None, srcSystem=1, srcComponent=1))
    unknown = snapshot(state_known=False)
    for mid in STATE_MSGS:
        assert b.build(mid, unknown) is None
        assert b.build(mid, snapshot()) is not None
    assert b.build(M.MAVLINK_MSG_ID_HIGHRES_IMU, unknown) is not None
    assert b.build(M.MAVLINK_MSG_ID_SYS_STATUS, unknown) is not None
