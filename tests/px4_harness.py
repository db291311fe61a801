"""Real PX4 SITL in the tests: fixtures that start it on a free instance and always stop it.

PX4 is found through ``$PX4_SITL_DIR`` (default ``../shared/px4-sitl`` beside the repository);
see :mod:`sitl_plant.px4`. Without it every ``px4`` test is skipped with one reason. In CI
(``CI`` set) a skipped ``px4`` test fails the run (``tests/conftest.py``), because CI has PX4.
"""

from __future__ import annotations

import pytest

from sitl_plant.px4 import Px4Sitl, Px4Unavailable, find_px4, start_px4

PX4_DIR, PX4_MISSING = find_px4()

requires_px4 = pytest.mark.skipif(PX4_DIR is None, reason=PX4_MISSING or "PX4 SITL unavailable")


def start_or_fail(mode: str = "sih", **kw) -> Px4Sitl:
    """Start PX4; a bundle that exists but does not boot is a test failure, not a skip."""
    if PX4_DIR is None:
        pytest.skip(PX4_MISSING)
    try:
        return start_px4(mode, **kw)
    except Px4Unavailable as exc:
        pytest.fail(str(exc))


@pytest.fixture(scope="module")
def px4_sih():
    """One PX4 SIH instance for a test module (real time); stopped after the module."""
    px4 = start_or_fail("sih")
    try:
        yield px4
    finally:
        px4.stop()
