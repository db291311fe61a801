"""The virtual Pixhawk's I/O: UDP/TCP sockets, wall-clock timeouts, persistence.

:func:`run_vehicle` (HIL over UDP or TCP) and :class:`MemoryHilLink` (HIL in memory, for
``--hil-link memory``) both serve the offboard/GCS links through :class:`LinkService`.
"""

from __future__ import annotations

import argparse
import logging
import math
import select
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from sitl_plant.hil.transport import CallbackTransport
from sitl_plant.vehicle import serial_link
from sitl_plant.vehicle.core import VirtualPixhawk, _counter
from sitl_plant.vehicle.options import build_vehicle

LOG = logging.getLogger("sitl_plant.vehicle")

#: largest telemetry datagram the runner builds (one Ethernet MTU of MAVLink frames)
MAX_BATCH_BYTES = 1400


def _batch(chunks: list[bytes]) -> list[bytes]:
    """Concatenate whole MAVLink frames into datagrams of at most MAX_BATCH_BYTES."""
    out: list[bytes] = []
    cur: list[bytes] = []
    size = 0
    for c in chunks:
        if cur and size + len(c) > MAX_BATCH_BYTES:
            out.append(b"".join(cur))
            cur, size = [], 0
        cur.append(c)
        size += len(c)
    if cur:
        out.append(b"".join(cur))
    return out


def _udp(bind: tuple[str, int]) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(bind)
    s.setblocking(False)
    return s


class LinkService:
    """The vehicle's offboard/GCS UDP links: receive and answer, flush telemetry.

    Shared by :func:`run_vehicle` (HIL over UDP/TCP) and :class:`MemoryHilLink` (HIL in
    memory). Sockets are non-blocking; replies go to the peer that sent the request,
    telemetry to the remote (and to the last peer if it differs).

    Parameters
    ----------
    vp : VirtualPixhawk
    links : dict[str, tuple[socket.socket, tuple[str, int]]]
        Link name -> (bound socket, telemetry remote).
    """

    #: per-link input budget of one pass (see :meth:`receive`)
    budget_datagrams = 32
    budget_s = 0.001

    def __init__(self, vp: VirtualPixhawk, links: dict[str, tuple[socket.socket, tuple[str, int]]]):
        self.vp = vp
        self.links = links
        self.peers: dict[str, tuple[str, int] | None] = {name: None for name in links}

    def sockets(self) -> list[socket.socket]:
        return [s for s, _ in self.links.values()]

    def receive(self, name: str) -> list[bytes]:
        """Handle the datagrams waiting on link ``name``, within the link's input budget
        (:attr:`budget_datagrams` datagrams or :attr:`budget_s` wall seconds per pass, so
        a flood on one link never starves the others or the HIL side; what is left waits
        in the socket, and the kernel drops what does not fit). Returns the HIL bytes
        released."""
        vp = self.vp
        ls = self.links[name][0]
        hil: list[bytes] = []
        t_end = time.monotonic() + self.budget_s
        for _ in range(self.budget_datagrams):
            try:
                data, addr = ls.recvfrom(65536)
            except (BlockingIOError, OSError):
                break
            self.peers[name] = addr
            replies = vp.handle_link(name, data)
            for dgram in _batch(replies) if len(replies) > 1 else replies:
                try:
                    ls.sendto(dgram, addr)
                except OSError:
                    _counter(vp.counts, "link_send_errors")
            while vp.errors:
                level, text = vp.errors.popleft()
                LOG.log(level, "%s link: %s", name, text)
            hil.extend(vp.drain("hil"))
            if time.monotonic() > t_end:
                _counter(vp.counts, f"{name}_input_budget_hits")
                break
        else:
            _counter(vp.counts, f"{name}_input_budget_hits")
        return hil

    def receive_ready(self, ready: list[socket.socket] | None = None) -> list[bytes]:
        """:meth:`receive` on the links whose socket is in ``ready`` (None: all)."""
        hil: list[bytes] = []
        for name, (ls, _) in self.links.items():
            if ready is None or ls in ready:
                hil.extend(self.receive(name))
        return hil

    def flush(self) -> None:
        """Send queued telemetry; like PX4's mavlink module, messages queued in one
        iteration share datagrams."""
        for name, (s, remote) in self.links.items():
            chunks = self.vp.drain(name)
            if not chunks:
                continue
            peer = self.peers[name]
            dsts = [remote] if peer in (None, remote) else [remote, peer]
            for dgram in _batch(chunks):
                for dst in dsts:
                    try:
                        s.sendto(dgram, dst)
                    except OSError:
                        _counter(self.vp.counts, "link_send_errors")

    def close(self) -> None:
        for s in self.sockets():
            s.close()


@dataclass(slots=True)
class HoldTimer:
    """Lockstep-offboard: never wait for the offboard side forever (wall clock [s])."""

    timeout_s: float
    since: float | None = None

    def check(self, vp: VirtualPixhawk, now: float) -> list[bytes]:
        """Start timing a hold, or release it once older than ``timeout_s``; returns the
        HIL bytes released."""
        if not vp.held:
            self.since = None
            return []
        if self.since is None:
            self.since = now
            return []
        if now - self.since > self.timeout_s:
            self.since = None
            return vp.release_held(detach=True)
        return []

    def remaining(self, now: float) -> float:
        """Wall seconds until the current hold is released (inf if none is timed)."""
        return math.inf if self.since is None else self.since + self.timeout_s - now


def _open_links(
    args: argparse.Namespace, vp: VirtualPixhawk
) -> dict[str, tuple[socket.socket, tuple[str, int]]]:
    """Bind the offboard (and GCS) sockets of ``args`` (raises OSError, closing them)."""
    links: dict[str, tuple[socket.socket, tuple[str, int]]] = {}
    try:
        links["offboard"] = serial_link.open_offboard(args) or (  # type: ignore[assignment]
            _udp(args.offboard_bind),
            args.offboard_remote,
        )
        if "gcs" in vp.links:
            links["gcs"] = (_udp(args.gcs_bind), args.gcs_remote)
    except OSError:
        for s, _ in links.values():
            s.close()
        raise
    return links


def _save_params(vp: VirtualPixhawk, args: argparse.Namespace) -> None:
    """Persist changed parameters to ``--params-file`` (if given)."""
    if vp.params_dirty and getattr(args, "params_file", None) is not None:
        try:
            Path(args.params_file).write_text(vp.params.to_json())
        except OSError as exc:
            LOG.warning("cannot save parameters: %s", exc)
        vp.params_dirty = False


class MemoryHilLink(CallbackTransport):
    """``sitl-plant run --hil-link memory``: the plant's HIL transport *is* the vehicle.

    The plant's :class:`~sitl_plant.hil.runner.HilPlant` and the
    :class:`VirtualPixhawk` exchange the same encoded HIL bytes as over UDP, but in one
    thread (no loopback hops, no GIL hand-over). The vehicle's offboard/GCS links stay
    real UDP sockets, serviced from the plant's calls: after every HIL frame (non-blocking
    receive, telemetry flush), and while the plant waits for its reply (``recv``), by
    ``select`` on the link sockets -- in ``--lockstep-offboard`` mode, while the vehicle
    holds the reply for the offboard answer, up to ``--lockstep-wall-timeout``.

    Parameters
    ----------
    vp : VirtualPixhawk
    service : LinkService
        The vehicle's links (closed by :meth:`close`).
    args : argparse.Namespace
        The vehicle's arguments (``lockstep_wall_timeout``, ``params_file``).
    """

    def __init__(self, vp: VirtualPixhawk, service: LinkService, args: argparse.Namespace):
        super().__init__(self._on_hil)
        self.vp = vp
        self.service = service
        self.args = args
        self.hold = HoldTimer(float(getattr(args, "lockstep_wall_timeout", 0.5)))
        self._socks = service.sockets()

    def _on_hil(self, data: bytes) -> list[bytes]:
        out = self.vp.handle_hil(data)
        out.extend(self._service(0.0))
        return out

    def _service(self, timeout_s: float) -> list[bytes]:
        """Serve the links (waiting at most ``timeout_s`` for a datagram); returns the
        HIL bytes released meanwhile."""
        if timeout_s > 0.0:
            try:
                ready, _, _ = select.select(self._socks, [], [], timeout_s)
            except (OSError, ValueError):
                ready = []
            hil = self.service.receive_ready(ready)
        else:
            hil = self.service.receive_ready()
        self.service.flush()
        hil.extend(self.hold.check(self.vp, time.monotonic()))
        _save_params(self.vp, self.args)
        return hil

    def recv(self, timeout_s: float) -> list[bytes]:
        """The HIL replies, waiting (and serving the links) at most ``timeout_s``."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            out = super().recv(0.0)
            if out:
                return out
            now = time.monotonic()
            if now >= deadline:
                return []
            for c in self.hold.check(self.vp, now):  # starts timing a new hold
                self.inject(c)
            wait = min(deadline - now, max(0.0, self.hold.remaining(now)) + 1e-4)
            for c in self._service(wait):
                self.inject(c)

    def close(self) -> None:
        super().close()
        self.service.close()
        LOG.info("virtual Pixhawk stopped: %s", self.vp.counters())


def open_memory_link(args: argparse.Namespace) -> MemoryHilLink:
    """The vehicle of ``args`` behind an in-memory HIL transport, its UDP links bound.

    Raises ValueError (bad settings) or OSError (cannot bind).
    """
    vp = build_vehicle(args)
    service = LinkService(vp, _open_links(args, vp))
    LOG.info("virtual Pixhawk up: HIL in memory, links %s", list(service.links))
    return MemoryHilLink(vp, service, args)


def run_vehicle(args: argparse.Namespace, stop: threading.Event) -> int:
    """Bind the HIL and offboard ports and serve until ``stop`` is set; returns 0.

    HIL: UDP server on ``--hil-udp`` (reply to whoever sent first), or TCP client of
    ``--hil-tcp``. Offboard/GCS: UDP from ``--*-bind`` to ``--*-remote`` (:class:`LinkService`).
    """
    try:
        vp = build_vehicle(args)
    except (ValueError, OSError) as exc:
        LOG.error("virtual Pixhawk: %s", exc)
        return 2
    hil_tcp = getattr(args, "hil_tcp", None)
    hil: socket.socket | None = None
    try:
        service = LinkService(vp, _open_links(args, vp))
    except OSError as exc:
        LOG.error("virtual Pixhawk: cannot bind: %s", exc)
        return 2
    if hil_tcp is None:
        try:
            hil = _udp(args.hil_udp)
        except OSError as exc:
            LOG.error("virtual Pixhawk: cannot bind: %s", exc)
            service.close()
            return 2
    link_socks = service.sockets()
    hil_peer: tuple[str, int] | None = None
    hil_rx_at = 0.0
    hold = HoldTimer(float(getattr(args, "lockstep_wall_timeout", 0.5)))
    LOG.info("virtual Pixhawk up: HIL %s, links %s", hil_tcp or args.hil_udp, list(service.links))

    def send_hil(chunks: list[bytes]) -> None:
        nonlocal hil
        for c in chunks:
            try:
                if hil_tcp is not None and hil is not None:
                    hil.sendall(c)
                elif hil is not None and hil_peer is not None:
                    hil.sendto(c, hil_peer)
            except OSError:
                _counter(vp.counts, "hil_send_errors")
                if hil_tcp is not None and hil is not None:  # a stalled TCP peer: reconnect
                    hil.close()
                    hil = None
                    return

    try:
        while not stop.is_set():
            if hil is None and hil_tcp is not None:  # (re)connect as a TCP client
                try:
                    # reads only after select() says readable; a send waits at most 1 s
                    hil = socket.create_connection(hil_tcp, timeout=1.0)
                    hil.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    send_hil(vp.hil_greeting())
                except OSError:
                    hil = None
                    stop.wait(0.5)
                    continue
            rl = link_socks + ([hil] if hil is not None else [])
            try:
                ready, _, _ = select.select(rl, [], [], 0.05)
            except (OSError, ValueError):
                ready = []
            if hil is not None and hil in ready:
                try:
                    if hil_tcp is not None:
                        data = hil.recv(65536)
                        if not data:
                            hil.close()
                            hil = None
                        else:
                            send_hil(vp.handle_hil(data, stream=True))
                    else:
                        while True:
                            try:
                                data, addr = hil.recvfrom(65536)
                            except BlockingIOError:
                                break
                            now = time.monotonic()
                            if hil_peer is None:
                                hil_peer = addr
                            elif addr != hil_peer:
                                if now - hil_rx_at < 2.0:
                                    _counter(vp.counts, "hil_foreign_datagrams")
                                    continue
                                # the first peer fell silent: a new simulator
                                hil_peer = addr
                                _counter(vp.counts, "hil_new_peers")
                                send_hil(vp.hil_greeting())
                            hil_rx_at = now
                            send_hil(vp.handle_hil(data))
                except OSError:
                    _counter(vp.counts, "hil_recv_errors")
            for name, (ls, _) in service.links.items():
                if ls in ready:
                    for c in service.receive(name):
                        send_hil([c])
            service.flush()
            send_hil(hold.check(vp, time.monotonic()))
            _save_params(vp, args)
    finally:
        service.close()
        if hil is not None:
            hil.close()
        LOG.info("virtual Pixhawk stopped: %s", vp.counters())
    return 0
