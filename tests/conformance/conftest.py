"""Two vehicles, one suite: every conformance test runs against real PX4 v1.14.3 SIH and
against our virtual Pixhawk (``sitl-plant run``), with the same client code.

The ``vehicle`` fixture (session scope, parametrized ``px4`` / ``virtual``) is a
:class:`Backend`: the offboard and GCS links (each behind a :class:`Relay`, so every test
and MAVSDK get their own client although PX4 keeps only its first partner), the vehicle's
system id and a clock helper (:meth:`Client.sleep_sim`, vehicle time). Both vehicles run
faster than real time (:data:`SPEED`); every client waits on the vehicle clock.

Expected differences: ``@differs(virtual="reason")`` marks a test ``xfail(strict=True)`` for
that backend only, so a change that closes the difference shows up as XPASS (a failure).
Each one is listed in ``docs/virtual-pixhawk.md`` ("Conformance with PX4").
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import Client
from tests.conformance.relay import Relay

#: simulation speed (x real time); clients live on the vehicle clock. PX4 SIH at 4x on
#: this loaded 2-core machine ends in "Preflight Fail: High Accelerometer Bias" after a
#: few minutes (its EKF on a jittery lockstep), so PX4 runs at 2x by default.
SPEED = float(os.environ.get("CONFORMANCE_SPEED", "4"))
PX4_SPEED = float(os.environ.get("CONFORMANCE_PX4_SPEED", "2"))
BACKENDS = ("px4", "virtual")
ROOT = Path(__file__).resolve().parents[2]


def differs(**reasons: str):
    """Mark a test as an expected difference on the named backends (strict xfail)."""
    return pytest.mark.differs(reasons)


def pytest_configure(config):
    config.addinivalue_line("markers", "differs(reasons): expected difference per backend")
    config.addinivalue_line("markers", "conformance: runs against PX4 SIH and the virtual Pixhawk")


def pytest_collection_modifyitems(config, items):
    for item in items:
        mark = item.get_closest_marker("differs")
        cs = getattr(item, "callspec", None)
        if mark is None or cs is None:
            continue
        backend = cs.params.get("vehicle")
        reason = mark.args[0].get(backend)
        if reason:
            item.add_marker(pytest.mark.xfail(strict=True, reason=f"{backend}: {reason}"))


@dataclasses.dataclass
class Backend:
    """One vehicle under test.

    Attributes
    ----------
    name : "px4" or "virtual".
    sysid : the vehicle's MAVLink system id.
    offboard, gcs : relays in front of the vehicle's offboard / GCS UDP links.
    speed : simulation speed (x real time).
    """

    name: str
    sysid: int
    offboard: Relay
    gcs: Relay
    speed: float
    stop: object = None
    param_set: object = None  # callable(name, value) through the vehicle's own console
    restarts: int = 0  # PX4 restarted after a persistent preflight failure (see ``off``)
    _clients: list = dataclasses.field(default_factory=list)

    def client(self, link: str = "offboard", **kw) -> Client:
        relay = self.offboard if link == "offboard" else self.gcs
        c = Client(relay.url, self.sysid, **kw)
        self._clients.append(c)
        c.wait_clock(60.0)
        assert c.wait_until(lambda: c.hb is not None, 3.0), f"{self.name}: no HEARTBEAT"
        return c

    def close_clients(self) -> None:
        while self._clients:
            self._clients.pop().close()


def _free_udp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_px4() -> Backend:
    sys.path.insert(0, str(ROOT / "tests"))
    from px4_harness import start_or_fail

    px4 = start_or_fail("sih", speed=PX4_SPEED)
    off = Relay(("127.0.0.1", px4.ports["offboard_listen"]))
    gcs = Relay(("127.0.0.1", px4.ports["gcs_listen"]))
    return Backend("px4", px4.sysid, off, gcs, PX4_SPEED, stop=px4.stop)


def _restart_px4(b: Backend) -> None:
    """A fresh PX4 SIH behind the same relays (a new instance: maybe a new system id)."""
    from px4_harness import start_or_fail

    b.close_clients()
    b.stop()
    px4 = start_or_fail("sih", speed=PX4_SPEED)
    b.offboard.vehicle = ("127.0.0.1", px4.ports["offboard_listen"])
    b.gcs.vehicle = ("127.0.0.1", px4.ports["gcs_listen"])
    b.sysid, b.stop = px4.sysid, px4.stop
    b.restarts += 1
    c = b.client()
    assert c.wait_until(
        lambda: "HOME_POSITION" in c.last and c.hb is not None, 60.0, wall_cap_s=120.0
    ), "px4: no HOME_POSITION after the restart"
    b.close_clients()


#: ``SYS_STATUS.onboard_control_sensors_health`` bit PX4 sets while its preflight checks
#: pass (MAV_SYS_STATUS_PREARM_CHECK)
PREARM_OK = 0x10000000


def _armable(c: Client, sim_s: float) -> bool:
    return c.wait_until(
        lambda: (
            "SYS_STATUS" in c.last
            and bool(c.last["SYS_STATUS"].onboard_control_sensors_health & PREARM_OK)
        ),
        sim_s,
    )


def _start_virtual() -> Backend:
    ports = [_free_udp() for _ in range(4)]
    log = tempfile.NamedTemporaryFile(prefix="conformance-virtual-", suffix=".log", delete=False)
    cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--hil-link", "memory",
        "--speed", f"{SPEED:g}",
        "--offboard-bind", f"127.0.0.1:{ports[0]}", "--offboard-remote", f"127.0.0.1:{ports[1]}",
        "--gcs-bind", f"127.0.0.1:{ports[2]}", "--gcs-remote", f"127.0.0.1:{ports[3]}",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)

    def stop() -> None:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        log.close()

    off = Relay(("127.0.0.1", ports[0]))
    gcs = Relay(("127.0.0.1", ports[2]))
    return Backend("virtual", 1, off, gcs, SPEED, stop=stop)


@pytest.fixture(scope="session", params=BACKENDS)
def vehicle(request):
    """The vehicle under test (see module docstring); ready: position valid, disarmed."""
    b = _start_px4() if request.param == "px4" else _start_virtual()
    try:
        c = b.client()
        assert c.wait_until(
            lambda: "HOME_POSITION" in c.last and c.hb is not None, 60.0, wall_cap_s=120.0
        ), f"{b.name}: no HOME_POSITION"
        if b.name == "virtual":
            # PX4's SITL startup (rcS) sets COM_OF_LOSS_T = COM_RC_LOSS_T = 0.5 x speed
            # factor: the setpoints and sticks of a wall-clock-paced client (ours, MAVSDK)
            # may pause 0.5 s of wall time on either backend
            for name in ("COM_OF_LOSS_T", "COM_RC_LOSS_T"):
                loss_s = 0.5 * b.speed
                pv = c.set_param(name, loss_s, M.MAV_PARAM_TYPE_REAL32)
                assert pv is not None and abs(pv.param_value - loss_s) < 1e-6, (name, pv)
        b.close_clients()
        yield b
    finally:
        b.close_clients()
        b.offboard.close()
        b.gcs.close()
        b.stop()


@pytest.fixture
def off(vehicle):
    """A pymavlink client on the offboard link; the vehicle is left disarmed and on the
    ground in AUTO.LOITER afterwards."""
    c = vehicle.client()
    if vehicle.name == "px4" and not _armable(c, 10.0):
        # PX4 SIH on a loaded machine sometimes ends in a preflight failure that outlives
        # the landing ("High Accelerometer Bias": every later arming refused); settle()
        # already waited 30 s of PX4 time for it to clear. A real vehicle would be
        # rebooted: so is this one, and the test starts on a healthy PX4.
        print("[conformance] PX4 preflight checks failing persistently: restarting PX4")
        _restart_px4(vehicle)
        c = vehicle.client()
    c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert c.wait_until(
        lambda: all(k in c.last for k in ("HOME_POSITION", "GLOBAL_POSITION_INT", "SYS_STATUS")),
        3.0,
    ), f"{vehicle.name}: no HOME_POSITION / GLOBAL_POSITION_INT / SYS_STATUS"
    yield c
    settle(c)
    vehicle.close_clients()


@pytest.fixture
def gcs(vehicle):
    c = vehicle.client("gcs", source_system=255)
    yield c


def settle(c: Client) -> None:
    """Back to the start state: landed, disarmed, AUTO.LOITER (wall cap ~60 s)."""
    c.stream(None)
    if c.armed():
        c.command(M.MAV_CMD_NAV_LAND)
        c.wait_armed(False, sim_s=40.0)
    if c.armed():
        c.disarm(force=True)
        c.wait_armed(False, sim_s=3.0)
    c.set_mode("LOITER")
    # PX4 SIH fails its preflight checks for a while after a landing ("horizontal
    # velocity unstable"): the next test starts armable
    _armable(c, 30.0)
    time.sleep(0.05)
