"""One connection syntax for every command: pymavlink and MAVSDK URLs -> :class:`LinkUrl`.

``autopilot fly`` talks through pymavlink, ``autopilot mission`` through MAVSDK; both accept
every form below and translate it for the library underneath (:meth:`LinkUrl.to_pymavlink`,
:meth:`LinkUrl.to_mavsdk`). The table is in ``docs/connections.md``.

========================  =============================  ===============================
meaning                   pymavlink form                 MAVSDK form
========================  =============================  ===============================
listen on UDP             ``udpin:HOST:PORT``            ``udpin://HOST:PORT``
send to UDP               ``udpout:HOST:PORT``           ``udpout://HOST:PORT``
TCP client                ``tcp:HOST:PORT``              ``tcpout://HOST:PORT`` (``tcp://``)
TCP server                ``tcpin:HOST:PORT``            ``tcpin://HOST:PORT``
serial device             ``DEVICE,BAUD``                ``serial://DEVICE:BAUD``
========================  =============================  ===============================

``serial:DEVICE:BAUD`` is accepted too, and ``udp:`` / ``udp://`` mean ``udpin``. An empty
listening host (``udpin://:14540``) means 127.0.0.1, not every interface: say ``0.0.0.0``
to listen on the network. Every malformed URL raises :class:`LinkUrlError`, a ValueError
whose message is one line that names the problem and lists the accepted forms.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import re
from dataclasses import dataclass
from typing import Literal

Kind = Literal["udpin", "udpout", "tcpout", "tcpin", "serial"]

ACCEPTED_FORMS = (
    "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, DEVICE,BAUD, "
    "serial:DEVICE:BAUD, udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, "
    "tcpin://HOST:PORT, serial://DEVICE:BAUD"
)

#: lowest and highest baud rate accepted [bit/s]
BAUD_MIN, BAUD_MAX = 300, 4_000_000

_PYMAVLINK_NET = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcpout",
                  "tcpin": "tcpin"}  # fmt: skip
_MAVSDK_NET = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcpout": "tcpout",
               "tcp": "tcpout", "tcpin": "tcpin"}  # fmt: skip
_TO_PYMAVLINK = {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcp", "tcpin": "tcpin"}
_HOSTNAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                       r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")  # fmt: skip


class LinkUrlError(ValueError):
    """A malformed connection URL; ``str()`` is one line ending with the accepted forms."""

    def __init__(self, url: str, reason: str):
        self.url = url
        self.reason = reason
        super().__init__(f"bad connection URL {url!r}: {reason} (accepted: {ACCEPTED_FORMS})")


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed, validated MAVLink connection.

    Attributes
    ----------
    kind : {"udpin", "udpout", "tcpout", "tcpin", "serial"}
        Listen on UDP / send to UDP / TCP client / TCP server / serial device.
    host : str
        IPv4 address or host name (network kinds; "" for serial).
    port : int
        1..65535 (network kinds; 0 for serial).
    device : str
        Serial device path, e.g. ``/dev/ttyACM0`` or ``COM3`` ("" for network kinds).
    baud : int
        Serial baud rate [bit/s] (0 for network kinds).
    """

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def is_serial(self) -> bool:
        """True for a serial device."""
        return self.kind == "serial"

    def to_pymavlink(self) -> str:
        """The URL in pymavlink's ``mavutil.mavlink_connection`` syntax."""
        if self.is_serial:
            return f"{self.device},{self.baud}"
        return f"{_TO_PYMAVLINK[self.kind]}:{self.host}:{self.port}"

    def to_mavsdk(self) -> str:
        """The URL in MAVSDK's ``add_any_connection`` syntax (MAVSDK v2+)."""
        if self.is_serial:
            return f"serial://{self.device}:{self.baud}"
        return f"{self.kind}://{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.to_pymavlink()


def parse_url(url: str) -> LinkUrl:
    """Parse any accepted form (see the module docstring) into a :class:`LinkUrl`.

    Raises :class:`LinkUrlError` with a one-line message.
    """
    if not isinstance(url, str) or not url.strip():
        raise LinkUrlError(str(url), "empty")
    text = url.strip()
    if any(c.isspace() for c in text):
        raise LinkUrlError(url, "contains white space")
    if "://" in text:
        scheme, rest = text.split("://", 1)
        scheme = scheme.lower()
        if scheme == "serial":
            dev, sep, baud = rest.rpartition(":")
            if not sep:
                raise LinkUrlError(
                    url, "serial needs DEVICE:BAUD, e.g. serial:///dev/ttyACM0:921600"
                )
            return _serial(url, dev, baud)
        if scheme not in _MAVSDK_NET:
            raise LinkUrlError(url, f"unknown scheme {scheme!r}")
        return _network(url, _MAVSDK_NET[scheme], rest)  # type: ignore[arg-type]
    head, sep, rest = text.partition(":")
    if sep and head.lower() in _PYMAVLINK_NET:
        return _network(url, _PYMAVLINK_NET[head.lower()], rest)  # type: ignore[arg-type]
    if sep and head.lower() == "serial":
        dev, sep2, baud = rest.rpartition(":")
        if not sep2:
            raise LinkUrlError(url, "serial needs DEVICE:BAUD, e.g. serial:/dev/ttyACM0:921600")
        return _serial(url, dev, baud)
    if "," in text:
        dev, _, baud = text.rpartition(",")
        return _serial(url, dev, baud)
    if text.startswith("/") or re.fullmatch(r"(?i)com[0-9]+(:.*)?", text):
        raise LinkUrlError(url, "a serial device needs its baud rate: DEVICE,BAUD")
    if sep:
        raise LinkUrlError(url, f"unknown scheme {head!r}")
    raise LinkUrlError(url, "not a URL (a serial device needs its baud rate: DEVICE,BAUD)")


def _network(url: str, kind: Kind, rest: str) -> LinkUrl:
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise LinkUrlError(url, "expected HOST:PORT")
    if not host:
        if kind in ("udpout", "tcpout"):
            raise LinkUrlError(url, "a host is needed to send to")
        host = "127.0.0.1"  # listening: loopback unless 0.0.0.0 is asked for
    _check_host(url, host)
    return LinkUrl(kind, host=host, port=_int(url, port_text, "port", 1, 65535))


def _check_host(url: str, host: str) -> None:
    if re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise LinkUrlError(url, f"bad IPv4 address {host!r}") from None
        return
    if not _HOSTNAME.match(host):
        raise LinkUrlError(url, f"bad host name {host!r}")


def _serial(url: str, device: str, baud_text: str) -> LinkUrl:
    if not device:
        raise LinkUrlError(url, "no serial device")
    baud = _int(url, baud_text, "baud rate", BAUD_MIN, BAUD_MAX)
    return LinkUrl("serial", device=device, baud=baud)


def _int(url: str, text: str, what: str, lo: int, hi: int) -> int:
    if not re.fullmatch(r"[0-9]{1,9}", text or ""):
        raise LinkUrlError(url, f"{what} {text!r} is not a number")
    v = int(text)
    if not lo <= v <= hi:
        raise LinkUrlError(url, f"{what} {v} out of range {lo}..{hi}")
    return v


# ----------------------------------------------------------------------- serial devices
class SerialDeviceError(OSError):
    """A serial device that cannot be used (absent, busy, no permission); one-line message."""

    def __str__(self) -> str:
        return str(self.strerror)


def check_serial_device(device: str) -> None:
    """Raise :class:`SerialDeviceError` if ``device`` is absent, busy or not accessible.

    "Busy" means another program holds it exclusively: ``TIOCEXCL`` (open fails with
    EBUSY) or an advisory ``flock`` (as pyserial's ``exclusive=True`` and this project's
    links take). The device is opened without becoming our controlling terminal and closed
    again; nothing is written. On systems without ``fcntl`` only existence is checked.
    """
    if not os.path.exists(device):
        raise SerialDeviceError(
            errno.ENOENT,
            f"serial device {device} not found (is the flight controller plugged in and "
            "powered? see /dev/serial/by-id/)",
        )
    try:
        import fcntl
    except ImportError:  # Windows: the library opening it reports a busy port
        return
    flags = os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK
    try:
        fd = os.open(device, flags)
    except OSError as exc:
        raise SerialDeviceError(exc.errno, _open_problem(device, exc)) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise SerialDeviceError(exc.errno, f"serial device {device} is busy "
                                        "(another program holds it)") from None  # fmt: skip
            raise
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _open_problem(device: str, exc: OSError) -> str:
    if exc.errno == errno.EBUSY:
        return f"serial device {device} is busy (another program holds it)"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"no permission to open serial device {device} (join the 'dialout' group)"
    return f"cannot open serial device {device}: {exc.strerror or exc}"


def lock_serial_fd(fd: int, device: str) -> None:
    """Take an exclusive advisory lock on an open serial descriptor for as long as it is
    open, so that a second program using the same convention sees it busy.

    Raises :class:`SerialDeviceError` if another holder has it. No-op without ``fcntl``.
    """
    try:
        import fcntl
    except ImportError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        raise SerialDeviceError(
            exc.errno, f"serial device {device} is busy (another program holds it)"
        ) from None


__all__ = [
    "ACCEPTED_FORMS",
    "BAUD_MAX",
    "BAUD_MIN",
    "LinkUrl",
    "LinkUrlError",
    "SerialDeviceError",
    "check_serial_device",
    "lock_serial_fd",
    "parse_url",
]
