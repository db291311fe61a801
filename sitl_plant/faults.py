"""A bad network, as a pure model: what happens to each datagram crossing a link.

:class:`FaultModel` is one direction of a link. It holds a seeded ``numpy`` Generator and
no clock or socket: time is an argument (seconds on whatever clock the caller runs, the
wall clock or the vehicle's). For each datagram arriving at ``t_s``,
:meth:`FaultModel.schedule` says when and what to deliver::

    schedule(t_s, datagram) -> [(deliver_at_s, bytes), ...]   # [] = lost, 2 entries = dup

and :meth:`FaultModel.garbage` makes the random datagrams injected between two instants.
The socket runner is :mod:`sitl_plant.proxy`.

Faults, per direction (:class:`LinkFaults`):

* ``loss``: probability that a datagram is dropped;
* ``delay_s``: one-way delay added to every datagram;
* ``jitter_s``: extra delay, uniform in ``[0, jitter_s]``. Order is kept (a datagram is
  never delivered before the one sent before it), so jitter alone never reorders;
* ``duplicate``: probability that a datagram is delivered twice (the copy right after);
* ``reorder``: probability that a datagram is held back ``reorder_hold_s`` beyond its
  delivery time, so that the datagrams after it overtake it;
* ``garbage_per_s``: rate [1/s] of injected random datagrams (a Poisson process). Half of
  them start like a MAVLink 2 frame (0xFD, a plausible header) with random payload and
  checksum, to exercise the receiver's parser, the others are random bytes.

Determinism: every datagram draws the same four uniforms whatever faults are enabled,
so one seed gives one fault sequence, and two configurations with the same seed see the
same random numbers for the same datagram.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

#: most bytes of one injected garbage datagram
GARBAGE_MAX_BYTES = 300


def _check_prob(name: str, v: float) -> None:
    if not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")


def _check_nonneg(name: str, v: float) -> None:
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class LinkFaults:
    """The faults of one direction of a link (all off by default).

    Attributes
    ----------
    loss, duplicate, reorder : float
        Probabilities per datagram, in [0, 1].
    delay_s, jitter_s, reorder_hold_s : float
        Seconds [s] on the caller's clock, >= 0.
    garbage_per_s : float
        Injected random datagrams per second [1/s], >= 0.
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_hold_s: float = 0.02
    garbage_per_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            _check_prob(name, getattr(self, name))
        for name in ("delay_s", "jitter_s", "reorder_hold_s", "garbage_per_s"):
            _check_nonneg(name, getattr(self, name))

    @property
    def clean(self) -> bool:
        """True when this direction passes everything unchanged and at once."""
        return all(getattr(self, f.name) == 0.0 for f in fields(self) if f.name != "reorder_hold_s")

    def describe(self) -> str:
        """A short human summary, e.g. ``loss 0.1, delay 50 ms`` (``clean`` if none)."""
        parts = []
        for name, scale, unit in (
            ("loss", 1, ""),
            ("delay_s", 1e3, " ms"),
            ("jitter_s", 1e3, " ms"),
            ("duplicate", 1, ""),
            ("reorder", 1, ""),
            ("garbage_per_s", 1, "/s"),
        ):
            v = getattr(self, name)
            if v:
                parts.append(f"{name.removesuffix('_s').removesuffix('_per')} {v * scale:g}{unit}")
        return ", ".join(parts) or "clean"


@dataclass
class FaultStats:
    """What one direction did to its traffic (counts of datagrams)."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    garbage: int = 0


@dataclass
class FaultModel:
    """One direction of a faulty link: a seeded, clock-free scheduler of datagrams.

    Parameters
    ----------
    faults : LinkFaults
        What to do to the traffic.
    rng : numpy.random.Generator
        The only source of randomness (seed it for a reproducible run).
    """

    faults: LinkFaults
    rng: np.random.Generator
    stats: FaultStats = field(default_factory=FaultStats)
    _last_at_s: float = -math.inf  # delivery time of the previous in-order datagram
    _garbage_t_s: float | None = None  # next garbage arrival [s]

    def schedule(self, t_s: float, datagram: bytes) -> list[tuple[float, bytes]]:
        """Deliveries of ``datagram`` received at ``t_s`` [s]: ``[(deliver_at_s, bytes)]``.

        Empty when the datagram is lost; two entries when it is duplicated. Delivery
        times are on the same clock as ``t_s`` and never earlier than ``t_s``.
        """
        f = self.faults
        u_loss, u_jit, u_dup, u_reo = self.rng.random(4)
        self.stats.received += 1
        if u_loss < f.loss:
            self.stats.dropped += 1
            return []
        at = t_s + f.delay_s + u_jit * f.jitter_s
        if u_reo < f.reorder:
            # held back: later datagrams overtake it; the in-order chain is not moved
            at = max(at, self._last_at_s) + f.reorder_hold_s
            self.stats.reordered += 1
        else:
            at = max(at, self._last_at_s)  # jitter never reorders
            self._last_at_s = at
        out = [(at, datagram)]
        if u_dup < f.duplicate:
            out.append((at, datagram))
            self.stats.duplicated += 1
        return out

    def garbage(self, t0_s: float, t1_s: float) -> list[tuple[float, bytes]]:
        """Random datagrams injected in ``(t0_s, t1_s]`` [s]: ``[(deliver_at_s, bytes)]``.

        A Poisson process of rate ``garbage_per_s``; call it with contiguous intervals.
        """
        rate = self.faults.garbage_per_s
        if rate <= 0.0 or not t1_s > t0_s:
            return []
        if self._garbage_t_s is None or self._garbage_t_s < t0_s:
            self._garbage_t_s = t0_s + float(self.rng.exponential(1.0 / rate))
        out = []
        while self._garbage_t_s <= t1_s:
            out.append((self._garbage_t_s, self._junk()))
            self._garbage_t_s += float(self.rng.exponential(1.0 / rate))
        self.stats.garbage += len(out)
        return out

    def _junk(self) -> bytes:
        n = int(self.rng.integers(1, GARBAGE_MAX_BYTES + 1))
        body = self.rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
        if self.rng.random() < 0.5 and n >= 12:
            # looks like a MAVLink 2 frame: magic, a payload length that fits, no flags
            plen = min(n - 12, 255)
            body = bytes((0xFD, plen, 0, 0)) + body[4:]
        return body


@dataclass(frozen=True)
class ProxyFaults:
    """Both directions of a link: ``up`` (towards the vehicle: commands and setpoints) and
    ``down`` (from the vehicle: telemetry)."""

    up: LinkFaults = LinkFaults()
    down: LinkFaults = LinkFaults()

    def models(self, seed: int) -> tuple[FaultModel, FaultModel]:
        """(up, down) models with independent streams spawned from ``seed``."""
        s_up, s_down = np.random.SeedSequence(seed).spawn(2)
        return (
            FaultModel(self.up, np.random.default_rng(s_up)),
            FaultModel(self.down, np.random.default_rng(s_down)),
        )

    def describe(self) -> str:
        """``up: ...; down: ...``."""
        return f"up: {self.up.describe()}; down: {self.down.describe()}"
