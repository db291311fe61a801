"""One connection syntax: every accepted form, its translations, and one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from autopilot.link.urls import ACCEPTED_FORMS, LinkUrl, LinkUrlError, parse_url

# (given, kind, pymavlink form, MAVSDK form)
FORMS = [
    ("udpin:127.0.0.1:14540", "udpin", "udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),
    ("udpin://127.0.0.1:14540", "udpin", "udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),
    ("udp:0.0.0.0:14550", "udpin", "udpin:0.0.0.0:14550", "udpin://0.0.0.0:14550"),
    ("udp://:14540", "udpin", "udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),
    ("udpin://:14540", "udpin", "udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),
    ("udpout:127.0.0.1:14580", "udpout", "udpout:127.0.0.1:14580", "udpout://127.0.0.1:14580"),
    ("udpout://10.0.0.2:14580", "udpout", "udpout:10.0.0.2:14580", "udpout://10.0.0.2:14580"),
    ("tcp:localhost:5760", "tcpout", "tcp:localhost:5760", "tcpout://localhost:5760"),
    ("tcp://127.0.0.1:5760", "tcpout", "tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
    ("tcpout://127.0.0.1:5760", "tcpout", "tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
    ("tcpin:0.0.0.0:5760", "tcpin", "tcpin:0.0.0.0:5760", "tcpin://0.0.0.0:5760"),
    ("tcpin://127.0.0.1:5760", "tcpin", "tcpin:127.0.0.1:5760", "tcpin://127.0.0.1:5760"),
    ("/dev/ttyACM0,921600", "serial", "/dev/ttyACM0,921600", "serial:///dev/ttyACM0:921600"),
    ("serial:/dev/ttyACM0:921600", "serial", "/dev/ttyACM0,921600", "serial:///dev/ttyACM0:921600"),
    ("serial:///dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0,57600", "serial:///dev/ttyUSB0:57600"),
    ("COM3,57600", "serial", "COM3,57600", "serial://COM3:57600"),
    ("serial://COM3:115200", "serial", "COM3,115200", "serial://COM3:115200"),
    ("/dev/serial/by-id/usb-PX4_FMU_v6X-if00,921600", "serial",
     "/dev/serial/by-id/usb-PX4_FMU_v6X-if00,921600",
     "serial:///dev/serial/by-id/usb-PX4_FMU_v6X-if00:921600"),
]  # fmt: skip


@pytest.mark.parametrize(("given", "kind", "pym", "sdk"), FORMS)
def test_every_form_parses_and_translates(given, kind, pym, sdk):
    u = parse_url(given)
    assert u.kind == kind
    assert u.to_pymavlink() == pym
    assert u.to_mavsdk() == sdk
    # both translations parse back to the same link
    assert parse_url(pym) == u and parse_url(sdk) == u
    assert isinstance(u, LinkUrl) and str(u) == pym


def test_link_url_is_frozen():
    u = parse_url("udpin:127.0.0.1:14540")
    with pytest.raises(AttributeError):
        u.port = 1  # type: ignore[misc]


BAD = [
    ("bogus:foo", "unknown scheme"),
    ("bogus://foo:1", "unknown scheme"),
    ("udpin:127.0.0.1:99999", "out of range"),
    ("udpin:127.0.0.1:0", "out of range"),
    ("udpin:127.0.0.1:-1", "not a number"),
    ("udpin:127.0.0.1:abc", "not a number"),
    ("udpin:127.0.0.1:99999999999999999999", "not a number"),
    ("udpin:127.0.0.1", "expected HOST:PORT"),
    ("udpin:14540", "expected HOST:PORT"),
    ("udpout://:14580", "a host is needed"),
    ("tcp:999.1.1.1:5760", "bad IPv4"),
    ("tcp:bad_host!:5760", "bad host name"),
    ("udpin:127.0.0.1 :14540", "white space"),
    ("/dev/ttyACM0,fast", "not a number"),
    ("/dev/ttyACM0,12", "out of range"),
    ("/dev/ttyACM0,99999999", "out of range"),
    (",921600", "no serial device"),
    ("/dev/ttyACM0", "baud rate"),
    ("/dev/ttyACM0:921600", "baud rate"),
    ("serial:///dev/ttyACM0", "DEVICE:BAUD"),
    ("serial:/dev/ttyACM0", "DEVICE:BAUD"),
    ("", "empty"),
    ("14540", "not a URL"),
]


@pytest.mark.parametrize(("given", "reason"), BAD)
def test_malformed_urls_get_one_line_with_the_accepted_forms(given, reason):
    with pytest.raises(LinkUrlError) as ei:
        parse_url(given)
    msg = str(ei.value)
    assert reason in msg
    assert "\n" not in msg and msg.endswith(f"(accepted: {ACCEPTED_FORMS})")
    assert isinstance(ei.value, ValueError)


@pytest.mark.parametrize(
    "argv",
    [
        ["fly", "step", "--dry-run", "--connect", "bogus:foo"],
        ["fly", "step", "--dry-run", "--connect", "udpin:127.0.0.1:99999"],
        ["mission", "clear", "--connect", "udpin://127.0.0.1:99999"],
        ["mission", "download", "--out", "x.yaml", "--connect", "bogus:foo"],
    ],
)
def test_the_clis_exit_2_with_one_line(argv, tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", *argv],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad connection URL" in lines[0] and "accepted:" in lines[0]
    assert not (tmp_path / "x.yaml").exists()


def test_fly_dry_run_takes_the_mavsdk_spelling(tmp_path):
    import json

    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "fly", "step", "--dry-run", "--json",
         "--connect", "udpout://127.0.0.1:14580"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["connect"] == "udpout:127.0.0.1:14580"


def test_mission_link_hands_mavsdk_its_own_syntax():
    from autopilot.mission.transfer import Link

    assert Link("udpin:127.0.0.1:14540").url == "udpin://127.0.0.1:14540"
    assert Link("/dev/ttyACM0,921600").url == "serial:///dev/ttyACM0:921600"
    assert Link("tcp:127.0.0.1:5760").url == "tcpout://127.0.0.1:5760"
    with pytest.raises(LinkUrlError):
        Link("bogus:foo")


def test_mavsdk_accepts_every_translation():
    """MAVSDK's own URL parser takes what to_mavsdk() makes (CONNECTION_URL_INVALID if not)."""
    import asyncio
    import os
    import tty

    from conftest import free_tcp_port, free_udp_port
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    master, slave = os.openpty()
    tty.setraw(slave)
    given = [
        f"udpin:127.0.0.1:{free_udp_port()}",
        f"udpout:127.0.0.1:{free_udp_port()}",
        f"tcpin:127.0.0.1:{free_tcp_port()}",
        f"{os.ttyname(slave)},921600",
    ]

    async def main() -> list[str]:
        failed = []
        for url in given:
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            try:
                await asyncio.wait_for(sdk.add_any_connection(parse_url(url).to_mavsdk()), 10)
            except Exception as exc:  # MavsdkConnectionError
                failed.append(f"{url}: {exc}")
        return failed

    try:
        assert asyncio.run(main()) == []
    finally:
        os.close(master)
        os.close(slave)
