"""Real PX4 SITL in the tests: fixtures that start it on a free instance and always stop it.

PX4 is found through ``$PX4_SITL_DIR`` (default ``../shared/px4-sitl`` beside the repository);
see :mod:`sitl_plant.px4`. Without it every ``px4`` test is skipped with one reason. In CI
(``CI`` set) a skipped ``px4`` test fails the run (``tests/conftest.py``), because CI has PX4.

Fixtures (every fixture whose name starts with ``px4_`` marks its tests ``px4``):

* ``px4_sih_shared`` (session): one SIH at real time, only for tests that read
  (heartbeat, parameters, console) and leave it as they found it (disarmed, on the ground);
* ``px4_sih`` (module): SIH at real time, for a module's own flights;
* ``px4_sih_fast`` (module): SIH at ``SIH_SPEED`` x real time, for clients on PX4's clock;
* ``px4_external_tcp`` / ``px4_external_udp`` (module): our plant (a thread) + PX4
  ``external`` on an instance N >= 1 over TCP / UDP, ready for takeoff;
* ``px4_factory`` (function): ``px4_factory("sih", speed=...)``, stopped after the test.

``tests/conftest.py`` re-exports ``px4_sih``; a module using another fixture imports it
(``from px4_harness import fixture_px4_sih_fast  # noqa: F401``).

PX4 answers only the first client that sends to a link, for its whole life, so every
shared fixture puts a hub in front of its links (``Px4Sitl.share_links``): talk to PX4
through ``px4.offboard_url`` / ``px4.gcs_url`` (``Px4Link``, ``Px4Monitor``), any number
of clients, one after the other or at once. Wait on PX4's clock (``time_boot_ms``),
never on the wall clock; wall limits are generous caps only.
"""

from __future__ import annotations

import math
import os
import threading
import time

import pytest

from sitl_plant.px4 import Px4Link, Px4Sitl, Px4Unavailable, find_px4, start_px4

PX4_DIR, PX4_MISSING = find_px4()

requires_px4 = pytest.mark.skipif(PX4_DIR is None, reason=PX4_MISSING or "PX4 SITL unavailable")

#: SIH speed factor for ``px4_sih_fast`` (PX4 scales COM_OF_LOSS_T etc. with it);
#: ``PX4_TEST_SIH_SPEED`` overrides it (e.g. 1 to measure at real time).
SIH_SPEED = float(os.environ.get("PX4_TEST_SIH_SPEED", "3"))
#: Plant pace (x real time) for the ``external`` fixtures; PX4 gets the same --speed
#: (``PX4_TEST_EXTERNAL_SPEED`` overrides it).
EXTERNAL_SPEED = float(os.environ.get("PX4_TEST_EXTERNAL_SPEED", "2"))
#: Wall-clock cap for PX4's boot under load (5-10 s on an idle 2-core machine).
BOOT_CAP_S = 90.0


def _skip_if_missing() -> None:
    if PX4_DIR is None:
        pytest.skip(PX4_MISSING)


def start_or_fail(mode: str = "sih", **kw) -> Px4Sitl:
    """Start PX4; a bundle that exists but does not boot is a test failure, not a skip."""
    _skip_if_missing()
    kw.setdefault("timeout_s", BOOT_CAP_S)
    try:
        return start_px4(mode, **kw)
    except Px4Unavailable as exc:
        pytest.fail(str(exc))


@pytest.fixture(scope="session", name="px4_sih_shared")
def fixture_px4_sih_shared():
    """One PX4 SIH (real time) for the whole session. Only for tests that leave it as they
    found it: disarmed on the ground, parameters at their defaults."""
    px4 = start_or_fail("sih").share_links()
    try:
        yield px4
    finally:
        px4.stop()


@pytest.fixture(scope="module")
def px4_sih():
    """One PX4 SIH instance for a test module (real time); stopped after the module."""
    px4 = start_or_fail("sih").share_links()
    try:
        yield px4
    finally:
        px4.stop()


@pytest.fixture(scope="module", name="px4_sih_fast")
def fixture_px4_sih_fast():
    """PX4 SIH at ``SIH_SPEED`` x real time for a module; stopped after it."""
    px4 = start_or_fail("sih", speed=SIH_SPEED).share_links()
    try:
        yield px4
    finally:
        px4.stop()


@pytest.fixture(name="px4_factory")
def fixture_px4_factory():
    """``px4_factory(mode, **start_px4 kwargs)`` -> Px4Sitl; all stopped after the test."""
    started: list[Px4Sitl] = []

    def factory(mode: str = "sih", **kw) -> Px4Sitl:
        px4 = start_or_fail(mode, **kw)
        started.append(px4)
        return px4

    try:
        yield factory
    finally:
        for px4 in started:
            px4.stop()


# ----------------------------------------------------------------------------- external
def plant_args(*argv: str):
    """``sitl-plant run --autopilot px4`` arguments (PX4's quad-X order on our plant)."""
    from autopilot.cli_dispatch import build_parser
    from sitl_plant.cli import SUBCOMMANDS

    base = ["run", "--autopilot", "px4", "--set", "airframe.geometry=x", "--log-level", "WARNING"]
    return build_parser("sitl-plant", "t", SUBCOMMANDS).parse_args([*base, *argv])


def start_external(udp: bool = False, speed: float = EXTERNAL_SPEED, *argv: str):
    """Our plant as PX4's HIL simulator, then PX4 ``external`` on an instance N >= 1 (so
    its system id is not 1 and the plant must learn it); waits for "Ready for takeoff!".

    Returns a :class:`sitl_plant.commands.run.PlantWithPx4` (``.plant``, ``.px4``)."""
    _skip_if_missing()
    from sitl_plant.commands.run import start_plant_with_px4

    extra = ["--hil-udp"] if udp else []
    args = plant_args("--speed", f"{speed:g}", *extra, *argv)
    try:
        both = start_plant_with_px4(args, exclude_instances=(0,))
    except Px4Unavailable as exc:
        pytest.fail(str(exc))
    both.px4.share_links()
    try:
        both.px4.wait_ready(BOOT_CAP_S)
    except BaseException as exc:
        both.stop()
        if isinstance(exc, Px4Unavailable):
            pytest.fail(str(exc))
        raise
    return both


@pytest.fixture(scope="module", name="px4_external_tcp")
def fixture_px4_external_tcp():
    """Our plant + PX4 external over TCP (PX4 connects to 4560+N), for a module."""
    both = start_external(udp=False)
    try:
        yield both
    finally:
        both.stop()


@pytest.fixture(scope="module", name="px4_external_udp")
def fixture_px4_external_udp():
    """Our plant + PX4 external over UDP (plant sends to 14560+N), for a module."""
    both = start_external(udp=True)
    try:
        yield both
    finally:
        both.stop()


# ----------------------------------------------------------------------------- observing
PX4_MODES = {
    65536: "MANUAL",
    131072: "ALTCTL",
    196608: "POSCTL",
    393216: "OFFBOARD",
    458752: "STABILIZED",
    33816576: "AUTO.TAKEOFF",
    50593792: "AUTO.LOITER",
    67371008: "AUTO.MISSION",
    84148224: "AUTO.RTL",
    100925440: "AUTO.LAND",
    134479872: "AUTO.PRECLAND",
}


def mode_name(custom_mode: int) -> str:
    """PX4's mode name of a heartbeat ``custom_mode`` (main<<16 | sub<<24)."""
    return PX4_MODES.get(int(custom_mode), f"custom_mode {int(custom_mode)}")


class Px4Monitor:
    """A background reader of one PX4 link (usually the GCS link, 18570+N) on PX4's clock.

    Records, with PX4's ``time_boot_ms`` at arrival: every HEARTBEAT (mode, armed,
    system status), every STATUSTEXT, the newest LOCAL_POSITION_NED and
    EXTENDED_SYS_STATE. Optionally asks PX4 for HEARTBEAT at ``heartbeat_hz`` (PX4 sends
    it at 1 Hz by default), for a finer mode-change timestamp.
    """

    def __init__(self, px4: Px4Sitl, url: str | None = None, heartbeat_hz: float = 0.0):
        self.link = Px4Link(url or px4.gcs_url, px4.sysid, source_system=247)
        self.heartbeats: list[tuple[float, int, int, int]] = []  # (t, custom, base, status)
        self.texts: list[tuple[float, str]] = []
        self.lpos = None
        self.max_up_m = -math.inf  # highest -z of LOCAL_POSITION_NED seen [m]
        self.ext_state = None
        self.params: dict[str, float] = {}
        self._heartbeat_hz = heartbeat_hz
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._run, name="px4-monitor", daemon=True)
        self.thread.start()

    @property
    def t(self) -> float:
        """PX4's clock [s] (NaN until known)."""
        return self.link.px4_time_s

    def _run(self) -> None:
        asked = False
        while not self._stop.is_set():
            msg = self.link.recv(0.1)
            if not asked and self._heartbeat_hz > 0 and math.isfinite(self.t):
                self.link.mav.command_long_send(
                    self.link.sysid, 1, 511, 0, 0, 1e6 / self._heartbeat_hz, 0, 0, 0, 0, 0
                )
                asked = True
            if msg is None:
                continue
            kind = msg.get_type()
            with self._lock:
                if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    self.heartbeats.append(
                        (self.t, msg.custom_mode, msg.base_mode, msg.system_status)
                    )
                elif kind == "STATUSTEXT":
                    self.texts.append((self.t, msg.text))
                elif kind == "LOCAL_POSITION_NED":
                    self.lpos = msg
                    self.max_up_m = max(self.max_up_m, -msg.z)
                elif kind == "EXTENDED_SYS_STATE":
                    self.ext_state = msg
                elif kind == "PARAM_VALUE":
                    self.params[msg.param_id] = msg.param_value

    # --- queries (thread-safe snapshots)
    @property
    def mode(self) -> str | None:
        with self._lock:
            return mode_name(self.heartbeats[-1][1]) if self.heartbeats else None

    @property
    def armed(self) -> bool | None:
        with self._lock:
            return bool(self.heartbeats[-1][2] & 128) if self.heartbeats else None

    def landed(self) -> bool:
        """EXTENDED_SYS_STATE says on ground."""
        e = self.ext_state
        return e is not None and e.landed_state == 1

    def param(self, name: str, wall_cap_s: float = 20.0) -> float:
        """A PX4 parameter read over MAVLink (PARAM_REQUEST_READ)."""
        self.params.pop(name, None)
        deadline = time.monotonic() + wall_cap_s
        while name not in self.params:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no PARAM_VALUE {name}")
            self.link.mav.param_request_read_send(self.link.sysid, 1, name.encode(), -1)
            time.sleep(0.3)
        return self.params[name]

    def wait(self, predicate, px4_s: float, wall_cap_s: float = 300.0, what: str = "") -> None:
        """Until ``predicate(self)`` within ``px4_s`` seconds of PX4's clock (from now)."""
        deadline = time.monotonic() + wall_cap_s
        while not math.isfinite(self.t):
            if time.monotonic() > deadline:
                raise TimeoutError("no PX4 clock")
            time.sleep(0.05)
        t0 = self.t
        while not predicate(self):
            if self.t - t0 > px4_s:
                raise TimeoutError(f"{what or 'condition'}: not within {px4_s} s of PX4 time")
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"{what or 'condition'}: wall cap {wall_cap_s} s after "
                    f"{self.t - t0:.1f} s of PX4 time"
                )
            time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2.0)
        self.link.close()

    def __enter__(self) -> Px4Monitor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
