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

PX4 answers the address it last heard from, so a client that *sends first* to
14580+N / 18570+N (``udpout:127.0.0.1:14580+N``) gets its own stream and never collides
with another instance on the shared 14540/14549/14550 ports. Instances are reserved with
a lock file per instance, so parallel tests (and parallel developers) never share one.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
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


def find_px4() -> tuple[Path | None, str]:
    """The PX4 bundle directory, or ``None`` and the reason none is usable."""
    env = os.environ.get("PX4_SITL_DIR")
    candidates: list[Path] = []
    if env:
        candidates.append(Path(env))
    else:
        root = _repo_root()
        if root is not None:
            candidates.append(root / DEFAULT_RELATIVE)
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
    root = cache_root or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    dest = root / "smcnn-px4-sitl" / key
    if (dest / ".complete").exists():
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    with open(dest.parent / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (dest / ".complete").exists():
            return dest
        tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{key}-"))
        shutil.rmtree(tmp)
        shutil.copytree(bundle, tmp, symlinks=True)
        for path in tmp.rglob("*"):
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
        if dest.exists():
            shutil.rmtree(dest)
        tmp.rename(dest)
    return dest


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
    lock_dir: Path | None = None, exclude: tuple[int, ...] = ()
) -> tuple[int, object]:
    """A free instance number and the open lock file that holds it (close to release)."""
    lock_dir = lock_dir or Path(tempfile.gettempdir()) / "smcnn-px4-instances"
    lock_dir.mkdir(parents=True, exist_ok=True)
    for n in INSTANCE_RANGE:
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

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def ports(self) -> dict[str, int]:
        return instance_ports(self.instance)

    @property
    def offboard_url(self) -> str:
        """pymavlink URL of the offboard link: send first, PX4 answers this socket."""
        return f"udpout:127.0.0.1:{self.ports['offboard_listen']}"

    @property
    def gcs_url(self) -> str:
        return f"udpout:127.0.0.1:{self.ports['gcs_listen']}"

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
    speed: float = 1.0,
    udp: bool = False,
    workdir: Path | None = None,
    bundle: Path | None = None,
    wait: bool = True,
    timeout_s: float = 60.0,
) -> Px4Sitl:
    """Start PX4 SITL (``sih`` or ``external``) on a free instance; wait until ready.

    For ``external``, start the simulator first (or pass ``wait=False`` and wait after
    connecting it): PX4 is not ready before it has sensors.

    Raises
    ------
    Px4Unavailable : no bundle, no free instance, or PX4 did not become ready.
    """
    if mode not in ("sih", "external"):
        raise ValueError(f"mode must be 'sih' or 'external', not {mode!r}")
    if bundle is None:
        bundle, why = find_px4()
        if bundle is None:
            raise Px4Unavailable(why)
    home = runnable_copy(bundle)
    lock = None
    if instance is None:
        instance, lock = reserve_instance()
    workdir = Path(workdir or tempfile.mkdtemp(prefix=f"px4-{mode}-{instance}-"))
    workdir.mkdir(parents=True, exist_ok=True)
    console_path = workdir / "console.txt"
    cmd = [str(home / "px4-sitl"), mode, "-i", str(instance), "-w", str(workdir)]
    if speed != 1.0:
        cmd += ["--speed", f"{speed:g}"]
    if udp:
        if mode != "external":
            raise ValueError("udp applies to mode 'external' only")
        cmd.append("--udp")
    with open(console_path, "wb") as out:
        proc = subprocess.Popen(
            cmd,
            cwd=workdir,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    px4 = Px4Sitl(mode, instance, workdir, console_path, proc, home, lock)
    if wait:
        try:
            px4.wait_ready(timeout_s)
        except BaseException:
            px4.stop()
            raise
    return px4
