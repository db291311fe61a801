"""Optional MAVLink 2 signing for the virtual Pixhawk's offboard/GCS links (pure helpers).

With a key configured, every outgoing packet is signed (13-byte trailer: link id,
48-bit timestamp in 10 us units since 2015-01-01, 6-byte SHA-256 signature) and every
incoming packet must carry a valid signature; the only unsigned message accepted is
HEARTBEAT (so that a peer without the key is still *seen*, but cannot command). This
mirrors what PX4 main and ArduPilot do; PX4 v1.14 itself has no signing.

The key file holds either 32 raw bytes, or 64 hex digits, or any other text, which is
hashed with SHA-256 into the key (the MAVProxy/QGC passphrase convention).

The signature is verified BEFORE the timestamp is accepted
(:func:`autopilot.link.transport.check_signature_first`): pymavlink's own check stores
a packet's stream timestamp first, so one forged packet with a timestamp near 2^48
would lock the real peer out of this link.

No clock: the caller passes the initial signing timestamp (wall time, since signing
timestamps must not go backwards across restarts).
"""

from __future__ import annotations

import hashlib
import string
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.link.transport import install_signature_check

#: 2015-01-01T00:00:00Z as a Unix time [s] (the MAVLink signing epoch)
SIGNING_EPOCH_UNIX_S = 1420070400
#: messages accepted without a signature while signing is on
UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_HEARTBEAT})


def key_from_bytes(data: bytes) -> bytes:
    """32-byte key from a key file's contents (raw, hex, or passphrase).

    Raises ValueError for an empty file.
    """
    if len(data) == 32:
        return bytes(data)
    text = data.decode("utf-8", "replace").strip()
    if not text:
        raise ValueError("signing key file is empty")
    if len(text) == 64 and all(c in string.hexdigits for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a key file (see :func:`key_from_bytes`); ValueError names the file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read signing key: {exc.strerror}") from None
    try:
        return key_from_bytes(data)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def signing_timestamp(unix_time_s: float) -> int:
    """MAVLink signing timestamp (10 us units since 2015-01-01) for a Unix time [s]."""
    return max(0, int((unix_time_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def _allow_unsigned(mav: mavlink2.MAVLink, msg_id: int) -> bool:
    return msg_id in UNSIGNED_ALLOWED


def enable_signing(
    mav: mavlink2.MAVLink, key: bytes, initial_timestamp: int, link_id: int = 0
) -> None:
    """Sign everything ``mav`` packs and reject unsigned input except HEARTBEAT.

    ``mav`` is one pymavlink ``MAVLink`` object used for both packing and parsing of
    one link; use a distinct ``link_id`` per link.
    """
    if len(key) != 32:
        raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
    s = mav.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.link_id = int(link_id) & 0xFF
    s.timestamp = max(int(initial_timestamp), 1)
    s.allow_unsigned_callback = _allow_unsigned
    install_signature_check(mav)
    mav.WIRE_PROTOCOL_VERSION = "2.0"


def signing_counts(mav: mavlink2.MAVLink) -> dict[str, int]:
    """Signing counters of ``mav`` (good, bad, unsigned accepted, rejected)."""
    s = mav.signing
    return {
        "sig_good": s.goodsig_count,
        "sig_bad": s.badsig_count,
        "unsigned_accepted": s.unsigned_count,
        "rejected": s.reject_count,
    }
