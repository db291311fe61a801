"""A loopback UDP relay that lets several short-lived clients share one PX4 port.

PX4 v1.14.3 (bundled SITL) answers only the FIRST address that sent to its UDP port
(console: ``partner IP: 127.0.0.1``); a second client socket on the same port gets no
heartbeat at all (observed: 5 heartbeats for the first client of 18570+N, 0 for the next).
A test that runs ``autopilot mission upload``, then ``download``, then ``clear`` as three
processes therefore needs one fixed socket towards PX4: this relay is that socket. Clients
talk to ``127.0.0.1:relay.port``; datagrams from PX4 go to the client heard from last.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading


class UdpRelay:
    """Forward between clients on ``port`` and ``target`` (host, port); call ``close()``."""

    def __init__(self, target: tuple[str, int]):
        self.target = target
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(("127.0.0.1", 0))
        self.port = self._front.getsockname()[1]
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind(("127.0.0.1", 0))
        self._client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._front, selectors.EVENT_READ, "front")
        sel.register(self._back, selectors.EVENT_READ, "back")
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.2):
                with contextlib.suppress(OSError):
                    data, addr = key.fileobj.recvfrom(65535)  # type: ignore[union-attr]
                    if key.data == "front":
                        self._client = addr
                        self._back.sendto(data, self.target)
                    elif self._client is not None:
                        self._front.sendto(data, self._client)
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._front.close()
        self._back.close()

    def __enter__(self) -> UdpRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
