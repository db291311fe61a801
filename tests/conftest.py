"""Shared test helpers. Tests never use fixed ports: helpers run in parallel."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs every property test with a fixed seed, so that a red run is reproducible and a
# rare example cannot make one run red and the next green; locally they explore freely.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

REPO = Path(__file__).resolve().parent.parent

from px4_harness import px4_sih  # noqa: E402,F401  (fixture re-exported to every test)


def pytest_configure(config):
    config.addinivalue_line("markers", "px4: needs the real PX4 SITL (skipped without it)")


def pytest_collection_modifyitems(config, items):
    # The conformance suite's PX4 half is opt-in (CONFORMANCE_PX4=1; about 7 min of PX4 SIH
    # flights): in the full suite on CI's 2 cores a third PX4 instance made the suite take
    # 11.5 min and starved the other PX4 flights (5 failures in one run, e.g.
    # test_px4_sih_flight's landing wait); see docs/px4-sitl.md. Its virtual half always runs.
    # The MAVSDK-Python example flows (tests/conformance/test_mavsdk_examples.py) are
    # opt-in too (CONFORMANCE_EXAMPLES=1): MAVSDK paces them by the wall clock, and in the
    # full suite on CI's 2 cores they failed 1 of 11 per run on the virtual Pixhawk (an
    # attitude hold, a mode seen late) and loaded the PX4 flights beside them.
    if not os.environ.get("CONFORMANCE_EXAMPLES"):
        drop = [i for i in items if "test_mavsdk_examples" in i.nodeid]
        if drop:
            config.hook.pytest_deselected(items=drop)
            items[:] = [i for i in items if "test_mavsdk_examples" not in i.nodeid]
    if not os.environ.get("CONFORMANCE_PX4"):
        keep, drop = [], []
        for item in items:
            cs = getattr(item, "callspec", None)
            px4_conf = cs is not None and cs.params.get("vehicle") == "px4"
            (drop if px4_conf and "conformance" in item.nodeid else keep).append(item)
        if drop:
            config.hook.pytest_deselected(items=drop)
            items[:] = keep
    # Every test using a PX4 fixture is a px4 test, so CI can insist that none was skipped.
    for item in items:
        cs = getattr(item, "callspec", None)
        on_px4 = cs is not None and cs.params.get("vehicle") == "px4"  # conformance backend
        if on_px4 or any(name.startswith("px4_") for name in getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.px4)
        # xdist (--dist loadgroup): a module's tests stay together on one worker (its
        # fixtures are shared), and the real-PX4 tests run in two groups, so that at most
        # two PX4 instances boot and fly at once on CI's 2 cores
        if on_px4 or item.get_closest_marker("px4") is not None:
            # real PX4 under CI load sometimes refuses to arm (preflight: accelerometer bias,
            # estimator not ready) through no fault of the code under test: one re-run, shown
            # as "rerun" in the summary (docs/px4-sitl.md). The assertions are unchanged.
            item.add_marker(pytest.mark.flaky(reruns=1))
            conf = "conformance" in item.nodeid or "mission_px4" in item.nodeid
            group = "px4-a" if conf or "plot_ulog" in item.nodeid else "px4-b"
        else:
            group = item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))


_PX4_SKIPPED: list[str] = []


def pytest_runtest_logreport(report):
    if report.skipped and "px4" in report.keywords:
        _PX4_SKIPPED.append(report.nodeid)


def pytest_sessionfinish(session, exitstatus):
    # CI has PX4: a skipped px4 test there means the harness is broken, which must be red.
    if os.environ.get("CI") and _PX4_SKIPPED:
        print(f"\nCI: {len(_PX4_SKIPPED)} PX4 test(s) were skipped; PX4 must run in CI:")
        for nodeid in _PX4_SKIPPED[:20]:
            print(f"  {nodeid}")
        session.exitstatus = 1


CONFIG = REPO / "config"


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def quad_config():
    """The shipped thesis airframe and gains."""
    from autopilot.config import load_quad_config

    return load_quad_config(CONFIG / "quad_thesis.yaml")


#: The real PX4 v1.14.3 SITL telemetry log (copied from shared/reference, see its README).
REFERENCE_TLOG = REPO / "tests" / "data" / "reference" / "px4-v1.14.3-sih-offboard.tlog"
