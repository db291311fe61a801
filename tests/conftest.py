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
