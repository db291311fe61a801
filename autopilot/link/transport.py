"""The only socket code of the offboard link: a thin wrapper around pymavlink's mavutil.

It moves messages and nothing else: open a pymavlink URL, send a message, wait for and
drain received messages, keep a ``.tlog`` of both directions, and optionally sign.

**A locked link (UDP).** pymavlink's ``udpin`` sends every packet to *every* address it
has heard from. Here received datagrams are read directly from the socket, each message
is tagged with its source address (``msg._src_addr``), and packets go to one address
only: before the lock, the last address that sent valid MAVLink; after
:meth:`Transport.lock_peer` (the daemon calls it once it has identified the vehicle),
only the vehicle's. Datagrams from any other address are then dropped unparsed and
counted (``dropped_foreign``).

**Signing** checks the signature *before* the timestamp
(:func:`check_signature_first`): pymavlink 2.4.50 stores a packet's stream timestamp
before it verifies the signature, so one forged packet with a timestamp near 2^48
would lock the real peer out.

URLs: ``udpin:127.0.0.1:14540`` (default; bind and answer the sender),
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, serial as
``/dev/ttyACM0,921600``, and the MAVSDK spellings of each (:mod:`autopilot.link.urls`,
``docs/connections.md``).

The ``.tlog`` is pymavlink's standard telemetry-log format: for each message an
8-byte big-endian microsecond UNIX timestamp followed by the raw MAVLink packet, so
``mavlogdump.py`` and MAVExplorer read it.
"""

from __future__ import annotations

import hashlib
import os
import select
import struct
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from autopilot.link.urls import check_serial_device, lock_serial_fd, parse_url  # noqa: E402


def load_signing_key(path: str | Path) -> bytes:
    """32-byte MAVLink 2 signing key from a file.

    The file holds either 32 raw bytes, 64 hex digits, or a passphrase (its SHA-256 is
    the key, as MAVProxy's ``signing setup PASSPHRASE`` does). Raises ValueError.
    """
    data = Path(path).read_bytes()
    if len(data) == 32:
        return data
    text = data.decode("utf-8", "strict").strip()
    if not text:
        raise ValueError(f"{path}: empty signing key file")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


_SIGN_TS = struct.Struct("<IH")


def check_signature_first(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """MAVLink 2 signature check that verifies the signature BEFORE it touches any state.

    Replaces pymavlink's ``MAVLink.check_signature`` (see :func:`install_signature_check`).
    Order: (1) the 6-byte SHA-256 signature over key + packet; a forged packet is
    refused here and changes nothing; (2) the timestamp: strictly newer than the last
    one of its (link id, system, component) stream (replays refused), and for a new
    stream not more than one minute behind our own timestamp. Only then is the stream
    timestamp stored. A far-future timestamp is accepted when it is validly signed, as
    the MAVLink spec says (only a key holder can make one; a companion computer without
    a real-time clock may legitimately be years behind its peer).
    """
    sig = mav.signing
    if sig.secret_key is None or len(msgbuf) < 13:
        return False
    h = hashlib.sha256()
    h.update(sig.secret_key)
    h.update(bytes(msgbuf[:-6]))
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    tlow, thigh = _SIGN_TS.unpack(bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    key = (msgbuf[-13], src_system, src_component)
    last = sig.stream_timestamps.get(key)
    if last is not None and timestamp <= last:
        return False  # replayed or reordered
    if last is None and timestamp + 6000 * 1000 < sig.timestamp:
        return False  # a new stream more than a minute old
    sig.stream_timestamps[key] = timestamp
    sig.timestamp = max(sig.timestamp, timestamp)
    return True


def install_signature_check(mav: Any) -> None:
    """Make the pymavlink ``MAVLink`` object ``mav`` use :func:`check_signature_first`."""
    mav.check_signature = types.MethodType(check_signature_first, mav)


def split_url(url: str) -> tuple[str, int | None]:
    """(device, baud) of any accepted URL (:mod:`autopilot.link.urls`; raises LinkUrlError)."""
    u = parse_url(url)
    return (u.device, u.baud) if u.is_serial else (u.to_pymavlink(), None)


def _open(device: str, kwargs: dict):
    """mavutil.mavlink_connection, with a serial port's failure as a one-line OSError."""
    try:
        return mavutil.mavlink_connection(device, dialect="common", **kwargs)
    except OSError:
        raise
    except Exception as exc:  # serial.SerialException and pymavlink's own errors
        raise OSError(f"cannot open {device}: {exc}") from None


def heartbeat_ids(data: bytes) -> tuple[int, int] | None:
    """(sysid, compid) if ``data`` starts with a MAVLink 1 or 2 HEARTBEAT header, else None.

    Reads the header only (no CRC check, no parser state touched): cheap enough for
    every datagram of a flood."""
    if len(data) >= 10 and data[0] == 0xFD and data[7] == data[8] == data[9] == 0:
        return data[5], data[6]
    if len(data) >= 6 and data[0] == 0xFE and data[5] == 0:
        return data[3], data[4]
    return None


class Transport:
    """A MAVLink connection with a tlog of every message sent and received.

    Parameters
    ----------
    url : str
        Any form of :mod:`autopilot.link.urls` (pymavlink or MAVSDK syntax).
    source_system, source_component : int
        Our ids.
    tlog_path : path or None
        Where to write the ``.tlog``.
    signing_key : bytes or None
        32-byte key: sign everything we send and accept only signed messages.
    clock : callable
        Wall-clock (UNIX seconds) used for the tlog timestamps.
    """

    def __init__(
        self,
        url: str,
        source_system: int,
        source_component: int,
        tlog_path: str | Path | None = None,
        signing_key: bytes | None = None,
        clock: Callable[[], float] = time.time,
    ):
        device, baud = split_url(url)
        kwargs: dict = {"source_system": source_system, "source_component": source_component}
        if baud is not None:
            kwargs["baud"] = baud
            check_serial_device(device)  # absent / busy / no permission: one-line OSError
        self.conn = _open(device, kwargs)
        if baud is not None:
            try:
                lock_serial_fd(self.conn.port.fileno(), device)
            except OSError:
                self.conn.close()
                raise
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.url = url
        self._clock = clock
        self._tlog = open(tlog_path, "wb") if tlog_path is not None else None  # noqa: SIM115
        self.sent = 0
        self.received = 0
        self.rejected_unsigned = 0
        self.dropped_foreign = 0
        self._udp = isinstance(self.conn, mavutil.mavudp)
        self._peer: Any = None  # locked address
        self._last_addr: Any = None  # last address that sent valid MAVLink (before the lock)
        #: after the lock: (sysid, compid) of the first HEARTBEAT from each foreign address
        #: (header only, never parsed; at most 16 addresses), for the daemon's claimant check
        self.foreign_heartbeats: dict[Any, tuple[int, int]] = {}
        if self._udp:
            self.conn.mav.file = self  # our write(): one destination, never every client
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("MAVLink 2 signing key must be 32 bytes")
            self.conn.setup_signing(
                signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=self._allow_unsigned,
                link_id=1,
            )
            install_signature_check(self.conn.mav)

    def _allow_unsigned(self, mav: object, msg_id: int) -> bool:
        self.rejected_unsigned += 1
        return False

    def fileno(self) -> int:
        """The underlying descriptor (for select)."""
        return self.conn.fd if self.conn.fd is not None else self.conn.port.fileno()

    def lock_peer(self, address: Any) -> None:
        """From now on hear and answer only ``address`` (UDP; no-op for other links)."""
        if self._udp and address is not None:
            self._peer = address

    @property
    def peer(self) -> Any:
        """The locked address (None before the lock or on non-UDP links)."""
        return self._peer

    def write(self, buf: bytes | bytearray) -> None:
        """UDP only (pymavlink calls it from ``mav.send``): to the one peer; raises OSError."""
        if self._peer is not None:
            dest = self._peer
        elif self.conn.udp_server:
            dest = self._last_addr
        else:
            dest = self.conn.destination_addr
        if dest is None:
            return  # udpin before anyone spoke: nobody to answer
        self.conn.port.sendto(bytes(buf), dest)

    def send(self, msg: object) -> None:
        """Encode (and sign) a pymavlink message and write it (OSError if the link fails)."""
        self.conn.mav.send(msg)
        self.sent += 1
        if self._tlog is not None:
            self._log(msg.get_msgbuf())  # type: ignore[attr-defined]

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` [s] until data is readable; True if readable."""
        if timeout_s <= 0.0:
            timeout_s = 0.0
        try:
            r, _, _ = select.select([self.fileno()], [], [], timeout_s)
        except (OSError, ValueError):
            return False
        return bool(r)

    def drain(self, limit: int = 500) -> list:
        """Every message already received (non-blocking), in arrival order."""
        if self._udp:
            return self._drain_udp(limit)
        out = []
        for _ in range(limit):
            try:
                m = self.conn.recv_msg()
            except (OSError, ConnectionError):
                break
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            self.received += 1
            if self._tlog is not None:
                self._log(m.get_msgbuf())
            out.append(m)
        return out

    def _drain_udp(self, limit: int) -> list:
        out: list = []
        sock = self.conn.port
        for _ in range(limit):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ECONNREFUSED after an ICMP port unreachable
            if self._peer is not None and addr != self._peer:
                self.dropped_foreign += 1
                if len(self.foreign_heartbeats) < 16 and addr not in self.foreign_heartbeats:
                    ids = heartbeat_ids(data)
                    if ids is not None:
                        self.foreign_heartbeats[addr] = ids
                continue
            try:
                msgs = self.conn.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a garbage datagram must never stop the loop
                msgs = []
            good = False
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                good = True
                m._src_addr = addr
                self.received += 1
                if self._tlog is not None:
                    self._log(m.get_msgbuf())
                out.append(m)
            if good and self._peer is None:
                self._last_addr = addr
        return out

    def _log(self, buf: bytes | bytearray) -> None:
        usec = int(self._clock() * 1e6) & ~3
        assert self._tlog is not None
        self._tlog.write(struct.pack(">Q", usec) + bytes(buf))

    def close(self) -> None:
        """Close the link and the tlog."""
        try:
            self.conn.close()
        finally:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None
