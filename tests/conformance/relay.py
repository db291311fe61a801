"""A loopback UDP fan-out in front of one vehicle link, so many clients can share it.

PX4 v1.14's UDP link answers the *first* address it hears from and keeps it ("partner IP"),
so one PX4 shared by a whole test session can talk to one socket only. The relay is that
socket: it sends first to the vehicle's listening port, forwards every datagram from the
vehicle to every client that has sent to the relay (within ``idle_s``), and every client
datagram to the vehicle. Each test (pymavlink or MAVSDK) opens its own client on
:attr:`Relay.url`. The same relay sits in front of the virtual Pixhawk, so both backends
see the same network.
"""

from __future__ import annotations

import select
import socket
import threading
import time


class Relay:
    """Forward between ``vehicle`` (host, port) and any local client of :attr:`port`."""

    def __init__(self, vehicle: tuple[str, int], idle_s: float = 30.0):
        self.vehicle = vehicle
        self.idle_s = idle_s
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # toward the vehicle
        self.up.bind(("127.0.0.1", 0))
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # toward the clients
        self.down.bind(("127.0.0.1", 0))
        self.port = self.down.getsockname()[1]
        for sock in (self.up, self.down):
            sock.setblocking(False)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.clients: dict[tuple[str, int], float] = {}
        self.from_vehicle = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True, name=f"relay-{self.port}")
        self._t.start()

    @property
    def url(self) -> str:
        """pymavlink URL for a new client (send first: ``udpout``)."""
        return f"udpout:127.0.0.1:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        return f"udpout://127.0.0.1:{self.port}"

    def _run(self) -> None:
        socks = [self.up, self.down]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(socks, [], [], 0.1)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if self.up in ready:
                for _ in range(256):
                    try:
                        data, _ = self.up.recvfrom(65536)
                    except (BlockingIOError, OSError):
                        break
                    self.from_vehicle += 1
                    for addr, seen in list(self.clients.items()):
                        if now - seen > self.idle_s:
                            self.clients.pop(addr, None)
                            continue
                        try:
                            self.down.sendto(data, addr)
                        except OSError:
                            self.clients.pop(addr, None)
            if self.down in ready:
                for _ in range(256):
                    try:
                        data, addr = self.down.recvfrom(65536)
                    except (BlockingIOError, OSError):
                        break
                    self.clients[addr] = now
                    try:
                        self.up.sendto(data, self.vehicle)
                    except OSError:
                        pass

    def forget(self, addr: tuple[str, int]) -> None:
        self.clients.pop(addr, None)

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.up.close()
        self.down.close()
