"""Start and stop the bundled real PX4 v1.14.3 SITL (``shared/px4-sitl``).

This is the one place that knows how to find PX4, make a runnable copy of it, choose a free
instance, wait until it is ready and always stop it. The test harness
(``tests/px4_harness.py``) and ``sitl-plant run --autopilot px4`` both use it.

Where PX4 is found
------------------
``$PX4_SITL_DIR`` if set, else ``../shared/px4-sitl`` relative to the repository (the
directory holding ``pyproject.toml``), else ``../shared/px4-sitl`` relative to the current
directory. :func:`find_px4` returns ``None`` with a reason when none is usable.

Why a copy
----------
The bundle's ``bin/px4-*`` console aliases must be symlinks to ``bin/px4`` (PX4's init
script runs ``px4-param``, ``px4-commander`` ... as programs). A bundle that lost its
symlinks (plain 3-byte files reading ``px4``, no execute bit, read-only) boots PX4 with no
parameters and no airframe. :func:`runnable_copy` copies the bundle once into a cache
directory and recreates the aliases as symlinks; it is reused by every later start.

Instances and ports (instance N is system id N+1)
-------------------------------------------------
| link | PX4 listens on | PX4 sends to |
|---|---|---|
| offboard ("onboard" mode) | UDP 14580+N | UDP 14540+N (N <= 9), 14549 (N > 9) |
| GCS ("normal" mode) | UDP 18570+N | UDP 14550 |
| external simulator | TCP client of 4560+N, or UDP 14560+N with ``--udp`` | |

PX4 answers the *first* address it hears from on a link, and only that one, for the rest
of its life (``MavlinkReceiver``: the partner address is set once; observed on the
bundled build: a second client on 18570+N gets nothing). So a client that *sends first*
to 14580+N / 18570+N (``udpout:127.0.0.1:14580+N``) gets its own stream and never
collides with another instance on the shared 14540/14549/14550 ports, but an instance
shared by several clients in turn (tests in a module) needs :meth:`Px4Sitl.share_links`:
a :class:`LinkHub` per link is PX4's one partner and relays to every local client.
Instances are reserved with a lock file per instance, so parallel tests (and parallel
developers) never share one.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

#: Where the bundle is looked for when $PX4_SITL_DIR is not set (relative to the repo).
DEFAULT_RELATIVE = Path("..") / "shared" / "px4-sitl"
#: Instances this module hands out (offboard port 14580+N stays below 14600).
INSTANCE_RANGE = range(0, 19)
READY_TEXT = "Ready for takeoff!"


class Px4Unavailable(RuntimeError):
    """PX4 SITL cannot be used here; the message says why."""


def _repo_root() -> Path | None:
    here = Path(__file__).resolve().parent.parent
    return here if (here / "pyproject.toml").exists() else None


def _main_checkout(root: Path) -> Path | None:
    """For a git worktree (``.git`` is a file), the main checkout it belongs to."""
    git = root / ".git"
    try:
        if not git.is_file():
            return None
        gitdir = Path(git.read_text().split("gitdir:", 1)[1].strip())
        common = gitdir / (gitdir / "commondir").read_text().strip()
        return common.resolve().parent
    except (OSError, IndexError):
        return None


def find_px4() -> tuple[Path | None, str]:
    """The PX4 bundle directory, or ``None`` and the reason none is usable.

    Looks in ``$PX4_SITL_DIR`` if set (and nowhere else); otherwise in
    ``../shared/px4-sitl`` beside the repository, beside the main checkout when the
    repository is a git worktree, and beside the current directory.
    """
    env = os.environ.get("PX4_SITL_DIR")
    candidates: list[Path] = []
    if env:
        candidates.append(Path(env))
    else:
        root = _repo_root()
        if root is not None:
            candidates.append(root / DEFAULT_RELATIVE)
            main = _main_checkout(root)
            if main is not None and main != root:
                candidates.append(main / DEFAULT_RELATIVE)
        candidates.append(Path.cwd() / DEFAULT_RELATIVE)
    for c in candidates:
        if (c / "px4-sitl").is_file() and (c / "bin" / "px4").is_file():
            return c.resolve(), ""
    where = ", ".join(str(c) for c in candidates)
    return None, f"PX4 SITL not found (looked in {where}; set PX4_SITL_DIR)"


def runnable_copy(bundle: Path, cache_root: Path | None = None) -> Path:
    """A copy of ``bundle`` whose ``bin/px4-*`` aliases are symlinks; made once, reused.

    Parameters
    ----------
    bundle : the PX4 bundle directory (holding ``px4-sitl``, ``bin/``, ``etc/``).
    cache_root : where copies live (default ``$XDG_CACHE_HOME`` or ``~/.cache``).
    """
    st = (bundle / "bin" / "px4").stat()
    key = hashlib.sha256(f"{bundle}:{st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()[:12]
    roots = [cache_root] if cache_root else _cache_roots()
    for root in roots:
        dest = root / "smcnn-px4-sitl" / key
        if (dest / ".complete").exists():
            return dest
        try:
            dest.parent.mkdir(parents=True, exist_ok=True)
            return _make_copy(bundle, dest, key)
        except OSError as exc:
            why = f"cannot make a runnable copy of {bundle} in {dest.parent}: {exc}"
    raise Px4Unavailable(why)


def _cache_roots() -> list[Path]:
    """``$XDG_CACHE_HOME`` or ``~/.cache``, then the temporary directory (read-only home)."""
    roots = []
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        roots.append(Path(xdg))
    else:
        try:
            roots.append(Path.home() / ".cache")
        except RuntimeError:  # no home directory at all
            pass
    roots.append(Path(tempfile.gettempdir()) / f"smcnn-cache-{os.getuid()}")
    return roots


def _make_copy(bundle: Path, dest: Path, key: str) -> Path:
    """Copy ``bundle`` to ``dest`` (under a lock, atomically by rename); see above."""
    with open(dest.parent / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (dest / ".complete").exists():
            return dest
        tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{key}-"))
        shutil.rmtree(tmp)
        try:
            _fill_copy(bundle, tmp)
        except BaseException:
            _force_rmtree(tmp)
            raise
        if dest.exists():
            _force_rmtree(dest)
        tmp.rename(dest)
    return dest


def _force_rmtree(path: Path) -> None:
    """Remove a tree even where the copy kept the bundle's read-only modes."""
    if not path.exists():
        return
    for p in [path, *path.rglob("*")]:
        if p.is_dir() and not p.is_symlink():
            p.chmod(p.stat().st_mode | 0o700)
    shutil.rmtree(path, ignore_errors=True)


def _fill_copy(bundle: Path, tmp: Path) -> None:
    """Copy ``bundle`` into ``tmp``, aliases as symlinks, marked complete."""
    # copy2 keeps the bundle's modes: a read-only bundle gives read-only directories,
    # so make everything owner-writable before touching the aliases
    shutil.copytree(bundle, tmp, symlinks=True)
    for path in [tmp, *tmp.rglob("*")]:
        if not path.is_symlink():
            path.chmod(path.stat().st_mode | 0o200)
    bindir = tmp / "bin"
    for alias in bindir.iterdir():
        if alias.name.startswith("px4-") and not alias.is_symlink():
            if alias.stat().st_size < 16 and alias.read_text().strip() == "px4":
                alias.unlink()
                alias.symlink_to("px4")
    for exe in (tmp / "px4-sitl", bindir / "px4"):
        exe.chmod(exe.stat().st_mode | 0o755)
    (tmp / ".complete").write_text("ok\n")


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def instance_ports(instance: int) -> dict[str, int]:
    """PX4's ports for ``instance`` (see the module docstring)."""
    return {
        "offboard_listen": 14580 + instance,
        "offboard_send": 14540 + instance if instance <= 9 else 14549,
        "gcs_listen": 18570 + instance,
        "gcs_send": 14550,
        "sim_tcp": 4560 + instance,
        "sim_udp": 14560 + instance,
    }


def reserve_instance(
    lock_dir: Path | None = None, exclude: tuple[int, ...] = (), only: int | None = None
) -> tuple[int, object]:
    """A free instance number and the open lock file that holds it (close to release).

    ``exclude``: instances not to hand out (e.g. 0, to test a system id other than 1);
    ``only``: this instance or none (Px4Unavailable if it is taken).
    """
    lock_dir = lock_dir or Path(tempfile.gettempdir()) / "smcnn-px4-instances"
    lock_dir.mkdir(parents=True, exist_ok=True)
    if only is not None and only not in INSTANCE_RANGE:
        raise Px4Unavailable(f"PX4 instance {only} out of range {INSTANCE_RANGE}")
    for n in INSTANCE_RANGE if only is None else (only,):
        if n in exclude:
            continue
        f = open(lock_dir / f"{n}.lock", "w")  # noqa: SIM115 - held for the instance's life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        p = instance_ports(n)
        if (
            _udp_free(p["offboard_listen"])
            and _udp_free(p["gcs_listen"])
            and _udp_free(p["sim_udp"])
            and _tcp_free(p["sim_tcp"])
        ):
            return n, f
        f.close()
    if only is not None:
        raise Px4Unavailable(f"PX4 instance {only} is in use (lock or ports taken)")
    raise Px4Unavailable("no free PX4 instance (all of 0..18 are in use)")


@dataclasses.dataclass
class Px4Sitl:
    """One running PX4 SITL process. Use as a context manager, or call :meth:`stop`.

    Attributes
    ----------
    mode : ``"sih"`` or ``"external"``.
    instance : PX4 instance N (system id N+1).
    workdir : PX4's working directory (``log/`` holds its ULogs).
    console_path : file receiving PX4's console output.
    """

    mode: str
    instance: int
    workdir: Path
    console_path: Path
    process: subprocess.Popen
    home: Path
    _lock: object = None
    hubs: dict = dataclasses.field(default_factory=dict)

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def ports(self) -> dict[str, int]:
        return instance_ports(self.instance)

    @property
    def offboard_url(self) -> str:
        """pymavlink URL of the offboard link: PX4's port (send first, PX4 answers this
        socket and no later one), or its hub after :meth:`share_links`."""
        hub = self.hubs.get("offboard")
        port = hub.port if hub is not None else self.ports["offboard_listen"]
        return f"udpout:127.0.0.1:{port}"

    @property
    def gcs_url(self) -> str:
        """pymavlink URL of the GCS link (as :attr:`offboard_url`)."""
        hub = self.hubs.get("gcs")
        port = hub.port if hub is not None else self.ports["gcs_listen"]
        return f"udpout:127.0.0.1:{port}"

    def share_links(self) -> Px4Sitl:
        """Put a :class:`LinkHub` in front of the offboard and GCS links, so that any
        number of clients, one after the other or at once, can use this instance through
        :attr:`offboard_url` / :attr:`gcs_url`. Call it before any client sends."""
        for name, key in (("offboard", "offboard_listen"), ("gcs", "gcs_listen")):
            if name not in self.hubs:
                self.hubs[name] = LinkHub(self.ports[key])
        return self

    def console(self) -> str:
        try:
            return self.console_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait_ready(self, timeout_s: float = 60.0, text: str = READY_TEXT) -> None:
        """Block until the console prints ``text``; raise with the console tail otherwise.

        The timeout is a wall-clock cap for PX4's boot (5-10 s on an idle 2-core machine).
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.console():
                return
            if self.process.poll() is not None:
                break
            time.sleep(0.1)
        tail = "\n".join(self.console().splitlines()[-25:])
        state = "exited" if self.process.poll() is not None else "still booting"
        raise Px4Unavailable(f"PX4 {self.mode} -i {self.instance} not ready ({state}):\n{tail}")

    def command(self, *args: str, timeout_s: float = 10.0) -> subprocess.CompletedProcess:
        """Run a PX4 console command, e.g. ``command("param", "set", "SIH_MASS", "1.2")``."""
        exe = self.home / "bin" / f"px4-{args[0]}"
        return subprocess.run(
            [str(exe), "--instance", str(self.instance), *args[1:]],
            cwd=self.workdir,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )

    def ulogs(self) -> list[Path]:
        """PX4's ULog files of this run, oldest first."""
        return sorted((self.workdir / "log").rglob("*.ulg"), key=lambda p: p.stat().st_mtime)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGINT, then SIGKILL after ``timeout_s``; releases the instance. Idempotent."""
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.process.wait(5)
        for hub in self.hubs.values():
            hub.close()
        if self._lock is not None:
            self._lock.close()
            self._lock = None
        return self.process.returncode

    def __enter__(self) -> Px4Sitl:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_px4(
    mode: str = "sih",
    *,
    instance: int | None = None,
    lock: object = None,
    speed: float = 1.0,
    udp: bool = False,
    workdir: Path | None = None,
    bundle: Path | None = None,
    wait: bool = True,
    timeout_s: float = 60.0,
) -> Px4Sitl:
    """Start PX4 SITL (``sih`` or ``external``) on a free instance; wait until ready.

    For ``external``, start the simulator first (or pass ``wait=False`` and wait after
    connecting it): PX4 is not ready before it has sensors. To open the simulator on
    PX4's port before PX4 starts, reserve the instance first and pass both::

        n, lock = reserve_instance()
        ... open TCP 4560+n (or UDP to 14560+n) ...
        px4 = start_px4("external", instance=n, lock=lock, wait=False)

    ``lock`` (from :func:`reserve_instance`) is then held by the returned
    :class:`Px4Sitl` and released by :meth:`Px4Sitl.stop`; with ``instance`` but no
    ``lock`` the caller is responsible for the instance being free.

    Raises
    ------
    Px4Unavailable : no bundle, no free instance, or PX4 did not become ready.
    """
    try:  # whatever fails before PX4 runs releases the instance handed in
        proc, home, instance, lock, workdir, console_path = _launch(
            mode, instance, lock, speed, udp, workdir, bundle
        )
    except BaseException:
        if lock is not None:
            lock.close()
        raise
    px4 = Px4Sitl(mode, instance, workdir, console_path, proc, home, lock)
    if wait:
        try:
            px4.wait_ready(timeout_s)
        except BaseException:
            px4.stop()
            raise
    return px4


def _launch(mode, instance, lock, speed, udp, workdir, bundle):
    """Validate, find the bundle, reserve an instance (unless given) and start PX4.

    Returns (process, home, instance, lock, workdir, console_path); raises before PX4
    runs (the caller releases ``lock``)."""
    if mode not in ("sih", "external"):
        raise ValueError(f"mode must be 'sih' or 'external', not {mode!r}")
    if udp and mode != "external":
        raise ValueError("udp applies to mode 'external' only")
    if not (speed > 0.0 and speed < 100.0):
        raise ValueError(f"speed must be in (0, 100), got {speed}")
    if instance is None and lock is not None:
        raise ValueError("lock without instance")
    if bundle is None:
        bundle, why = find_px4()
        if bundle is None:
            raise Px4Unavailable(why)
    home = runnable_copy(bundle)
    new_lock = None
    if instance is None:
        instance, new_lock = reserve_instance()
    try:
        workdir = Path(workdir or tempfile.mkdtemp(prefix=f"px4-{mode}-{instance}-"))
        workdir.mkdir(parents=True, exist_ok=True)
        console_path = workdir / "console.txt"
        cmd = [str(home / "px4-sitl"), mode, "-i", str(instance), "-w", str(workdir)]
        if speed != 1.0:
            cmd += ["--speed", f"{speed:g}"]
        if udp:
            cmd.append("--udp")
        # PX4 runs in its own session (stopped as a group), so it would outlive a test run
        # killed with SIGKILL on a shared machine; SIGTERM it when its parent dies
        setpriv = shutil.which("setpriv")
        if setpriv:
            cmd = [setpriv, "--pdeathsig", "TERM", *cmd]
        with open(console_path, "wb") as out:
            proc = subprocess.Popen(
                cmd,
                cwd=workdir,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
    except BaseException:
        if new_lock is not None:
            new_lock.close()
        raise
    return proc, home, instance, new_lock or lock, workdir, console_path


# ===================================================================== a client on PX4's clock
class Px4Link:
    """A pymavlink client of one PX4 link that sends first and keeps PX4's clock.

    PX4 answers the address it last heard from, so the link sends a HEARTBEAT
    (MAV_TYPE_ONBOARD_CONTROLLER, component 191) at once and every wall second while it
    is read. :attr:`px4_time_s` is the newest ``time_boot_ms`` PX4 sent (sim time, which
    runs ``--speed`` times faster than the wall clock, or slower on a loaded machine).

    Parameters
    ----------
    url : pymavlink URL, e.g. ``Px4Sitl.offboard_url`` (``udpout:127.0.0.1:14580+N``).
    sysid : PX4's system id (instance + 1); messages from other systems are ignored.
    source_system : our system id.
    """

    def __init__(self, url: str, sysid: int, source_system: int = 246) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self._mavutil = mavutil
        self.conn = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=191, dialect="common"
        )
        self.sysid = sysid
        self.px4_time_s = math.nan
        self._last_hb = -math.inf

    @property
    def mav(self):
        """The pymavlink MAVLink object (``link.mav.command_long_send(...)``)."""
        return self.conn.mav

    def heartbeat(self, force: bool = False) -> None:
        """Our HEARTBEAT, at most once per wall second unless ``force``."""
        now = time.monotonic()
        if force or now - self._last_hb >= 1.0:
            self.conn.mav.heartbeat_send(18, 8, 0, 0, 0)  # ONBOARD_CONTROLLER, INVALID
            self._last_hb = now

    def recv(self, timeout_s: float = 0.1):
        """The next message from PX4's system (or None); updates :attr:`px4_time_s`."""
        self.heartbeat()
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None or msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != self.sysid:
            return None
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None and msg.get_srcComponent() == 1:
            self.px4_time_s = t_ms * 1e-3
        return msg

    def wait_clock(self, wall_cap_s: float = 60.0) -> float:
        """Block until PX4's clock is known (a message with ``time_boot_ms``); returns it."""
        deadline = time.monotonic() + wall_cap_s
        while not math.isfinite(self.px4_time_s):
            if time.monotonic() > deadline:
                raise Px4Unavailable(f"no time_boot_ms from system {self.sysid} in {wall_cap_s} s")
            self.recv(0.2)
        return self.px4_time_s

    def wait_for(self, predicate, px4_s: float, wall_cap_s: float = 300.0, what: str = ""):
        """The first message for which ``predicate(msg)`` is true, within ``px4_s`` seconds
        of PX4's clock (from now); ``wall_cap_s`` is only a generous wall-clock cap.

        Raises
        ------
        TimeoutError : not seen in time (the message says on which clock).
        """
        t0 = self.wait_clock(min(wall_cap_s, 60.0))
        deadline = time.monotonic() + wall_cap_s
        while True:
            msg = self.recv(0.2)
            if msg is not None and predicate(msg):
                return msg
            if self.px4_time_s - t0 > px4_s:
                raise TimeoutError(f"{what or 'condition'}: not within {px4_s} s of PX4 time")
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"{what or 'condition'}: wall-clock cap {wall_cap_s} s reached after "
                    f"{self.px4_time_s - t0:.1f} s of PX4 time"
                )

    def sleep_px4(self, px4_s: float, wall_cap_s: float = 300.0) -> None:
        """Read (and drop) messages for ``px4_s`` seconds of PX4's clock."""
        t0 = self.wait_clock(min(wall_cap_s, 60.0))
        deadline = time.monotonic() + wall_cap_s
        while self.px4_time_s - t0 < px4_s and time.monotonic() < deadline:
            self.recv(0.2)

    def wait_local_position(self, px4_s: float = 30.0, wall_cap_s: float = 300.0):
        """The first LOCAL_POSITION_NED (PX4 sends it once its local position is valid,
        xy and z) within ``px4_s`` of PX4's clock."""
        return self.wait_for(
            lambda m: m.get_type() == "LOCAL_POSITION_NED", px4_s, wall_cap_s, "local position"
        )

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Px4Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LinkHub:
    """One PX4 UDP link shared by several local clients.

    PX4 answers only the first address it hears from on a link. The hub claims that
    place at once (one byte, which PX4's receiver takes as its partner and cannot parse)
    and then relays: every datagram a client sends to :attr:`port` goes to PX4, and
    every datagram from PX4 goes to each client heard from in the last ``client_ttl_s``
    wall seconds. Clients use ``udpout:127.0.0.1:<port>`` and must send first (pymavlink
    and MAVSDK send heartbeats).
    """

    def __init__(self, px4_port: int, client_ttl_s: float = 30.0) -> None:
        import threading

        self.px4 = ("127.0.0.1", px4_port)
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.down.bind(("127.0.0.1", 0))
        self.port = self.down.getsockname()[1]
        self.ttl_s = client_ttl_s
        self.clients: dict[tuple[str, int], float] = {}
        self.relayed_up = 0
        self.relayed_down = 0
        self._stop = threading.Event()
        self._send(self.up, b"\x00", self.px4)  # become PX4's partner on this link
        self._thread = threading.Thread(target=self._run, name=f"px4-hub-{px4_port}", daemon=True)
        self._thread.start()

    @staticmethod
    def _send(sock: socket.socket, data: bytes, dst: tuple[str, int]) -> None:
        try:
            sock.sendto(data, dst)
        except OSError:  # ICMP port unreachable from a gone client, or PX4 not up yet
            pass

    def _run(self) -> None:
        import select

        while not self._stop.is_set():
            try:
                readable, _, _ = select.select([self.up, self.down], [], [], 0.2)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            for sock in readable:
                try:
                    data, src = sock.recvfrom(65536)
                except OSError:
                    continue
                if sock is self.down:
                    self.clients[src] = now
                    self._send(self.up, data, self.px4)
                    self.relayed_up += 1
                elif src == self.px4:
                    for client, seen in list(self.clients.items()):
                        if now - seen > self.ttl_s:
                            del self.clients[client]
                        else:
                            self._send(self.down, data, client)
                    self.relayed_down += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.up.close()
        self.down.close()
