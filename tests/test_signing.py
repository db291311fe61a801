"""MAVLink 2 signing on both ends verifies the signature BEFORE it accepts the timestamp
(issue 11, failure 5): forged, replayed and far-future packets, for the daemon's
transport check and the virtual Pixhawk's (sitl_plant/vehicle/signing.py)."""

from __future__ import annotations

import hashlib
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.link.transport import install_signature_check
from sitl_plant.vehicle.signing import enable_signing

KEY = hashlib.sha256(b"test key").digest()
T0 = 300_000_000_000  # a signing timestamp (10 us units since 2015), ~ 2016


def sender(link_id: int = 2, ts: int = T0, key: bytes = KEY) -> mavlink2.MAVLink:
    m = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    m.signing.secret_key = key
    m.signing.sign_outgoing = True
    m.signing.link_id = link_id
    m.signing.timestamp = ts
    return m


def hb(m: mavlink2.MAVLink) -> bytes:
    return mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(m)


def cmd(m: mavlink2.MAVLink) -> bytes:
    return mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(m)


def forged(packet: bytes, timestamp: int) -> bytes:
    """The packet with its timestamp replaced (the signature is then wrong)."""
    b = bytearray(packet)
    b[-12:-6] = struct.pack("<IH", timestamp & 0xFFFFFFFF, timestamp >> 32)
    return bytes(b)


def daemon_rx() -> mavlink2.MAVLink:
    """The daemon side: pymavlink's check replaced as Transport does it."""
    rx = mavlink2.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    rx.signing.sign_outgoing = True
    rx.signing.link_id = 1
    rx.signing.timestamp = T0
    rx.signing.allow_unsigned_callback = lambda mav, msg_id: False
    install_signature_check(rx)
    return rx


def vehicle_rx() -> mavlink2.MAVLink:
    """The virtual Pixhawk side: enable_signing."""
    rx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx.robust_parsing = True
    enable_signing(rx, KEY, T0, link_id=0)
    return rx


def accepted(rx: mavlink2.MAVLink, data: bytes) -> list[str]:
    return [m.get_type() for m in (rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


RECEIVERS = {"daemon": daemon_rx, "vehicle": vehicle_rx}


@pytest.mark.parametrize("side", list(RECEIVERS))
def test_forged_far_future_packet_does_not_lock_out_the_peer(side):
    """GIVEN a good peer WHEN one packet with a bad signature and timestamp 2^48-2 arrives
    THEN it is refused and the peer's next good packets are still accepted."""
    rx, tx = RECEIVERS[side](), sender()
    assert accepted(rx, cmd(tx)) == ["COMMAND_LONG"]
    assert accepted(rx, forged(cmd(tx), 2**48 - 2)) == []
    for _ in range(3):
        assert accepted(rx, cmd(tx)) == ["COMMAND_LONG"]


def test_pymavlinks_own_check_has_the_bug_we_fix():
    """The unpatched pymavlink check (what both ends used before): locked out."""
    rx = mavlink2.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    rx.signing.timestamp = T0
    rx.signing.allow_unsigned_callback = lambda mav, msg_id: False
    tx = sender()
    assert accepted(rx, cmd(tx)) == ["COMMAND_LONG"]
    accepted(rx, forged(cmd(tx), 2**48 - 2))
    assert accepted(rx, cmd(tx)) == []  # the bug: the good peer is now refused


@pytest.mark.parametrize("side", list(RECEIVERS))
def test_replayed_packet_is_refused(side):
    rx, tx = RECEIVERS[side](), sender()
    p = cmd(tx)
    assert accepted(rx, p) == ["COMMAND_LONG"]
    assert accepted(rx, p) == []  # the same bytes again: same timestamp
    assert accepted(rx, cmd(tx)) == ["COMMAND_LONG"]


@pytest.mark.parametrize("side", list(RECEIVERS))
def test_wrong_key_and_tampered_payload_are_refused(side):
    rx = RECEIVERS[side]()
    assert accepted(rx, cmd(sender(key=hashlib.sha256(b"other").digest()))) == []
    p = bytearray(cmd(sender()))
    p[12] ^= 0x01  # payload byte flipped (CRC fixed is not needed: signature covers it)
    assert accepted(rx, bytes(p)) == []


@pytest.mark.parametrize("side", list(RECEIVERS))
def test_far_future_timestamps_forged_vs_signed(side):
    """A forged far-future timestamp changes nothing, on a new stream too; a *validly*
    signed one (a peer whose clock is years ahead, e.g. ours has no RTC) is accepted,
    as the MAVLink spec says, and moves our own timestamp forward."""
    rx = RECEIVERS[side]()
    assert accepted(rx, forged(cmd(sender(link_id=7)), 2**48 - 2)) == []
    assert accepted(rx, cmd(sender(link_id=7))) == ["COMMAND_LONG"]
    ahead = T0 + 100_000 * 86_400 * 365
    assert accepted(rx, cmd(sender(link_id=8, ts=ahead))) == ["COMMAND_LONG"]
    assert rx.signing.timestamp >= ahead


@pytest.mark.parametrize("side", list(RECEIVERS))
def test_a_new_stream_more_than_a_minute_old_is_refused(side):
    rx = RECEIVERS[side]()
    assert accepted(rx, cmd(sender(link_id=5, ts=T0 - 7_000_000))) == []
    assert accepted(rx, cmd(sender(link_id=6, ts=T0 - 1_000_000))) == ["COMMAND_LONG"]


def test_vehicle_side_still_sees_unsigned_heartbeats_only():
    rx = vehicle_rx()
    plain = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    assert accepted(rx, hb(plain)) == ["HEARTBEAT"]
    assert accepted(rx, cmd(plain)) == []
