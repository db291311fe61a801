"""Byte movers for the HIL link: UDP client, TCP server, and an in-memory pair.

A transport only moves bytes and tracks its peer; it never parses MAVLink and never
logs (the runner does both). All are used the same way::

    t.send(data) -> bool            # False if there is nobody to send to (dropped)
    t.recv(timeout_s) -> list[bytes]  # waits up to timeout_s for the first chunk
    t.ready                         # a peer is there to talk to
    t.stream                        # True: bytes are a stream (TCP), else datagrams
    t.counters                      # foreign datagrams, refused peers, disconnects, ...

Peers. ``UdpClient`` sends to one fixed address (the autopilot's, as PX4's
``simulator_mavlink -u PORT`` binds it) and accepts datagrams only from that address;
anything else is a second peer, counted and dropped. ``TcpServer`` accepts exactly one
client (PX4 connects to the simulator on 4560); a second connection is accepted and
closed at once, counted.
"""

from __future__ import annotations

import select
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

_RECV_SIZE = 65536
_SEND_TIMEOUT_S = 1.0  # a TCP peer that stops reading is dropped after this
# Reads never wait, even if someone made the socket blocking (it is non-blocking here; a
# socket with a *timeout* would still wait in Python before recv, so none is ever set).
_DONTWAIT = socket.MSG_DONTWAIT


@dataclass(slots=True)
class LinkCounters:
    """Transport-level events (mutable; read by the runner for its statistics).

    Attributes
    ----------
    foreign_datagrams : int
        UDP datagrams from an address other than the peer's (dropped).
    refused_peers : int
        TCP connections beyond the first (accepted and closed at once).
    disconnects : int
        TCP peer went away.
    send_errors : int
        Sends that failed (ICMP port unreachable, broken pipe, full buffer).
    connects : int
        TCP peers accepted.
    """

    foreign_datagrams: int = 0
    refused_peers: int = 0
    disconnects: int = 0
    send_errors: int = 0
    connects: int = 0


def parse_host_port(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"HOST:PORT"`` or ``"PORT"`` -> (host, port); ValueError naming the input."""
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host, port_s = default_host, text
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"bad address {text!r}: expected HOST:PORT") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"bad address {text!r}: port out of range")
    return (host or default_host), port


class _UdpEnd:
    """A non-blocking UDP socket that talks to one peer at a time (shared by both ends).

    Subclasses say who the peer is: :meth:`_dest` (where to send) and :meth:`_accept`
    (whether a datagram from ``src`` is the peer's; others are counted and dropped).
    """

    stream = False

    def __init__(self, bind: tuple[str, int]) -> None:
        self.counters = LinkCounters()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.bind(bind)
        self._sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        """The (host, port) we send from and receive on."""
        return self._sock.getsockname()

    def _dest(self) -> tuple[str, int] | None:
        raise NotImplementedError

    def _accept(self, src: tuple[str, int]) -> bool:
        raise NotImplementedError

    def send(self, data: bytes) -> bool:
        dest = self._dest()
        if dest is None:
            return False
        try:
            self._sock.sendto(data, dest)
            return True
        except OSError:  # ICMP port unreachable reported late, buffer full, ...
            self.counters.send_errors += 1
            return False

    def recv(self, timeout_s: float) -> list[bytes]:
        out: list[bytes] = []
        try:
            readable, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return out
        if not readable:
            return out
        while True:
            try:
                data, src = self._sock.recvfrom(_RECV_SIZE)
            except BlockingIOError:
                break
            except OSError:  # e.g. ConnectionRefused from an earlier send
                self.counters.send_errors += 1
                break
            if not self._accept(src[:2]):
                self.counters.foreign_datagrams += 1
                continue
            out.append(data)
        return out

    def close(self) -> None:
        self._sock.close()


class UdpClient(_UdpEnd):
    """Send to a fixed UDP address; take answers on the socket we send from.

    Parameters
    ----------
    target : (host, port)
        Where the autopilot listens (PX4: ``simulator_mavlink start -u 14560``).
    bind : (host, port)
        Our local address; port 0 picks a free one.
    """

    def __init__(self, target: tuple[str, int], bind: tuple[str, int] = ("127.0.0.1", 0)) -> None:
        self.target = _resolve(target)
        super().__init__(bind)

    @property
    def ready(self) -> bool:
        """UDP needs no connection: always ready to send."""
        return True

    def _dest(self) -> tuple[str, int]:
        return self.target

    def _accept(self, src: tuple[str, int]) -> bool:
        return src == self.target


class TcpServer:
    """Listen on ``(host, port)`` and serve exactly one client at a time.

    Parameters
    ----------
    listen : (host, port)
        Default 127.0.0.1:4560 (PX4's stock simulator port); port 0 picks a free one.
    """

    stream = True

    def __init__(self, listen: tuple[str, int] = ("127.0.0.1", 4560)) -> None:
        self.counters = LinkCounters()
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(listen)
        self._srv.listen(2)
        self._srv.setblocking(False)
        self._cli: socket.socket | None = None
        self.peer: tuple[str, int] | None = None
        self.generation = 0  # increments with each accepted client

    @property
    def local_address(self) -> tuple[str, int]:
        """The (host, port) we listen on."""
        return self._srv.getsockname()

    @property
    def ready(self) -> bool:
        """A client is connected."""
        return self._cli is not None

    def send(self, data: bytes) -> bool:
        if self._cli is None:
            return False
        try:
            _send_all(self._cli, data)
            return True
        except OSError:
            self.counters.send_errors += 1
            self._drop()
            return False

    def recv(self, timeout_s: float) -> list[bytes]:
        socks = [self._srv] if self._cli is None else [self._srv, self._cli]
        try:
            readable, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return []
        out: list[bytes] = []
        # read the client first: if it has just closed, a new client may take its place
        if self._cli is not None and self._cli in readable:
            while self._cli is not None:
                try:
                    data = self._cli.recv(_RECV_SIZE, _DONTWAIT)
                except BlockingIOError:
                    break
                except OSError:
                    self._drop()
                    break
                if not data:
                    self._drop()
                    break
                out.append(data)
        if self._srv in readable:
            self._accept()
        return out

    def _accept(self) -> None:
        try:
            conn, addr = self._srv.accept()
        except OSError:
            return
        if self._cli is not None:
            self.counters.refused_peers += 1
            conn.close()
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._cli = conn
        self.peer = addr[:2]
        self.generation += 1
        self.counters.connects += 1

    def _drop(self) -> None:
        if self._cli is not None:
            self._cli.close()
            self._cli = None
            self.peer = None
            self.counters.disconnects += 1

    def close(self) -> None:
        self._drop()
        self._srv.close()


class UdpServer(_UdpEnd):
    """The autopilot's end of the UDP link: bind, reply to whoever sent first.

    This is what PX4's ``simulator_mavlink start -u PORT`` does; used by the stand-in
    autopilots of tests and benchmarks. Datagrams from any other address are counted
    and dropped.
    """

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 14560)) -> None:
        super().__init__(bind)
        self.peer: tuple[str, int] | None = None

    @property
    def ready(self) -> bool:
        """Someone has sent to us (so we know where to answer)."""
        return self.peer is not None

    def _dest(self) -> tuple[str, int] | None:
        return self.peer

    def _accept(self, src: tuple[str, int]) -> bool:
        if self.peer is None:
            self.peer = src
            self.counters.connects += 1
        return src == self.peer


class TcpClient:
    """The autopilot's end of the TCP link: connect to the simulator (PX4 does this).

    ``connect(timeout_s)`` retries until the server accepts or the timeout passes.
    """

    stream = True

    def __init__(self, server: tuple[str, int] = ("127.0.0.1", 4560)) -> None:
        self.counters = LinkCounters()
        self.server = server
        self._sock: socket.socket | None = None

    @property
    def ready(self) -> bool:
        return self._sock is not None

    def connect(self, timeout_s: float = 5.0) -> bool:
        """Connect, retrying every 50 ms for up to ``timeout_s`` [s]; True on success."""
        deadline = time.monotonic() + timeout_s
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                sock.settimeout(max(0.05, min(1.0, deadline - time.monotonic())))
                sock.connect(self.server)
            except OSError:
                sock.close()
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.05)
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = sock
            self.counters.connects += 1
            return True

    def send(self, data: bytes) -> bool:
        if self._sock is None:
            return False
        try:
            _send_all(self._sock, data)
            return True
        except OSError:
            self.counters.send_errors += 1
            self.close()
            return False

    def recv(self, timeout_s: float) -> list[bytes]:
        if self._sock is None:
            time.sleep(max(0.0, timeout_s))
            return []
        try:
            readable, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return []
        out: list[bytes] = []
        while readable and self._sock is not None:
            try:
                data = self._sock.recv(_RECV_SIZE, _DONTWAIT)
            except BlockingIOError:
                break
            except OSError:
                data = b""
            if not data:
                self.counters.disconnects += 1
                self.close()
                break
            out.append(data)
        return out

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class CallbackTransport:
    """In-memory link to a pure peer: ``peer(data) -> replies`` runs on every send.

    For tests and benchmarks of the runner without sockets (deterministic). Replies
    are queued and returned by :meth:`recv` in order.
    """

    def __init__(self, peer: Callable[[bytes], list[bytes]], stream: bool = False) -> None:
        self.counters = LinkCounters()
        self.stream = stream
        self._peer = peer
        self._inbox: deque[bytes] = deque()
        self.ready = True

    def send(self, data: bytes) -> bool:
        self._inbox.extend(self._peer(data))
        return True

    def recv(self, timeout_s: float) -> list[bytes]:
        if not self._inbox:  # behave like a quiet socket: wait out the timeout
            time.sleep(max(0.0, timeout_s))
        out = list(self._inbox)
        self._inbox.clear()
        return out

    def inject(self, data: bytes) -> None:
        """Queue unsolicited bytes as if the peer had sent them."""
        self._inbox.append(data)

    def close(self) -> None:
        self._inbox.clear()


def _send_all(sock: socket.socket, data: bytes) -> None:
    """Write all of ``data`` to a non-blocking TCP socket: one ``send`` in the usual
    case; if the kernel buffer is full, wait for it (at most ``_SEND_TIMEOUT_S``).
    Raises OSError (incl. TimeoutError) if the peer does not take the bytes."""
    try:
        n = sock.send(data)
    except BlockingIOError:
        n = 0
    if n < len(data):
        sock.settimeout(_SEND_TIMEOUT_S)
        try:
            sock.sendall(data[n:])
        finally:
            sock.setblocking(False)


def _resolve(addr: tuple[str, int]) -> tuple[str, int]:
    """(host, port) with the host resolved to an IPv4 address (to compare sources)."""
    host, port = addr
    infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    if not infos:
        raise ValueError(f"cannot resolve {host!r}")
    return infos[0][4][0], port
