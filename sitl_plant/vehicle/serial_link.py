"""The virtual Pixhawk's offboard link over a serial device (``--offboard-serial PATH[,BAUD]``).

A real Pixhawk speaks MAVLink to a companion computer over USB (``/dev/ttyACM0``) or a
TELEM port at 921600 baud: a byte stream, not datagrams. :class:`SerialLink` gives the
runner's :class:`sitl_plant.vehicle.runner.LinkService` the small socket-like face it
uses for UDP (``recvfrom`` / ``sendto`` / ``fileno`` / ``close``):

* ``recvfrom`` returns one whole MAVLink frame at a time: received bytes are re-framed with
  pymavlink's own parser (resynchronising after garbage, checking CRCs), so the vehicle's
  per-datagram handling sees what it sees over UDP. BlockingIOError when nothing is ready.
* ``sendto`` writes without blocking, as PX4's mavlink module does on a full UART: what
  does not fit in ``max_pending_bytes`` is dropped and counted, never queued without bound.

The device is opened with pyserial (raw 8N1, no flow control) and locked exclusively, so a
second program on the same device is refused with a clear message.
"""

from __future__ import annotations

import argparse
import os
import time

from pymavlink.dialects.v20 import common as mavlink2

#: the "peer address" of a serial link (there is one peer: the other end of the wire)
SERIAL_PEER = ("serial", 0)
DEFAULT_BAUD = 921600
#: wall seconds a read of a failed device waits before it reports the failure again
DEAD_DEVICE_BACKOFF_S = 0.05


def parse_serial_spec(text: str) -> tuple[str, int]:
    """``PATH`` or ``PATH,BAUD`` -> (path, baud) (argparse type; default 921600 baud)."""
    path, sep, baud = text.rpartition(",")
    if not sep:
        path, baud = text, str(DEFAULT_BAUD)
    if not path:
        raise argparse.ArgumentTypeError(f"expected PATH[,BAUD], got {text!r}")
    try:
        b = int(baud)
    except ValueError:
        raise argparse.ArgumentTypeError(f"baud rate {baud!r} is not a number") from None
    if not 300 <= b <= 4_000_000:
        raise argparse.ArgumentTypeError(f"baud rate {b} out of range 300..4000000")
    return path, b


def add_serial_argument(group) -> None:
    """Register ``--offboard-serial`` on an argument group of the vehicle's parser."""
    group.add_argument(
        "--offboard-serial", type=parse_serial_spec, default=None, metavar="PATH[,BAUD]",
        help="speak the offboard link on this serial device instead of UDP (as a Pixhawk's "
        f"USB/TELEM2 port; baud {DEFAULT_BAUD} if not given)",
    )  # fmt: skip


class SerialLink:
    """A serial device behind a datagram-like interface (see the module docstring).

    Parameters
    ----------
    path : str
        Device path (``/dev/ttyUSB0``, a pty slave, ``COM3``).
    baud : int
        Baud rate [bit/s] (ignored by USB CDC and ptys, as on a real Pixhawk's USB).
    max_pending_bytes : int
        Bytes that may wait for the device before new frames are dropped.
    """

    def __init__(self, path: str, baud: int = DEFAULT_BAUD, max_pending_bytes: int = 16384):
        import serial  # pyserial

        if not os.path.exists(path) and not path.upper().startswith("COM"):
            raise OSError(f"serial device {path} not found")
        try:
            self._port = serial.Serial(
                path, baud, timeout=0, write_timeout=0, exclusive=True,
                rtscts=False, dsrdtr=False, xonxoff=False,
            )  # fmt: skip
        except (serial.SerialException, ValueError) as exc:
            if "lock" in str(exc).lower():
                raise OSError(f"serial device {path} is busy (another program holds it)") from None
            raise OSError(f"cannot open serial device {path}: {exc}") from None
        self.path = path
        self.baud = baud
        self.max_pending_bytes = max_pending_bytes
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True
        self._frames: list[bytes] = []
        self._pending = bytearray()
        self.dropped_bytes = 0
        self.bad_bytes = 0
        self.read_errors = 0

    def fileno(self) -> int:
        """The device descriptor (for select)."""
        return self._port.fileno()

    def recvfrom(self, bufsize: int = 65536) -> tuple[bytes, tuple[str, int]]:
        """The next whole received MAVLink frame and :data:`SERIAL_PEER`.

        Raises BlockingIOError when no whole frame has arrived, OSError if the device is gone.
        """
        if not self._frames:
            try:
                data = self._port.read(max(1, min(bufsize, self._port.in_waiting or 1)))
            except OSError as exc:  # pyserial's SerialException: the far end is gone
                # select() keeps reporting a dead device readable: back off instead of
                # spinning, and keep failing until the device returns or the run stops
                self.read_errors += 1
                time.sleep(DEAD_DEVICE_BACKOFF_S)
                raise OSError(f"serial device {self.path}: {exc}") from None
            if data:
                for msg in self._mav.parse_buffer(data) or []:
                    if isinstance(msg, mavlink2.MAVLink_bad_data):
                        self.bad_bytes += len(msg.get_msgbuf())
                        continue
                    self._frames.append(bytes(msg.get_msgbuf()))
        if not self._frames:
            raise BlockingIOError("no whole MAVLink frame yet")
        return self._frames.pop(0), SERIAL_PEER

    def sendto(self, data: bytes, addr: object = None) -> int:
        """Queue ``data`` (whole frames) and write what the device takes now; returns len."""
        if len(self._pending) + len(data) > self.max_pending_bytes:
            self.dropped_bytes += len(data)
            self._flush()
            raise OSError("serial transmit buffer full: frame dropped")
        self._pending += data
        self._flush()
        return len(data)

    def _flush(self) -> None:
        if not self._pending:
            return
        try:
            n = self._port.write(bytes(self._pending))
        except Exception as exc:  # pyserial: SerialTimeoutException on a full buffer
            if "timeout" in type(exc).__name__.lower():
                return
            raise OSError(f"serial write failed: {exc}") from None
        del self._pending[: n or 0]

    def close(self) -> None:
        """Close the device."""
        self._port.close()


def open_offboard(args: argparse.Namespace) -> tuple[SerialLink, tuple[str, int]] | None:
    """The (link, peer) of ``--offboard-serial``, or None when it is not given."""
    spec = getattr(args, "offboard_serial", None)
    if spec is None:
        return None
    path, baud = spec
    return SerialLink(path, baud), SERIAL_PEER


__all__ = [
    "DEFAULT_BAUD",
    "SERIAL_PEER",
    "SerialLink",
    "add_serial_argument",
    "open_offboard",
    "parse_serial_spec",
]
