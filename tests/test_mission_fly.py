"""Flying ``config/missions/step.yaml`` both ways on the whole virtual vehicle (loopback UDP):

* uploaded with ``autopilot mission upload`` (MAVSDK mission_raw) and flown by the virtual
  Pixhawk in AUTO.MISSION (armed and started by a plain pymavlink GCS);
* flown by the offboard daemon (``autopilot fly``) in OFFBOARD with the SMC-NN controller.

Both must complete: reach the step target (1, 1, 5) m ENU, hold it, land and disarm.
``plot_tracks`` draws both tracks together; with ``MISSION_TRACKS_PNG=path`` set, the
AUTO.MISSION test (which also runs the daemon flight) writes the figure there
(``docs/missions-step-tracks.png`` was made that way).
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.cli import main as cli_main
from autopilot.frames import ned_to_enu

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(240)]

REPO = Path(__file__).resolve().parent.parent
STEP = REPO / "config" / "missions" / "step.yaml"
SPEED = 4.0  # plant pace: x real time (vehicle timeouts run in sim time)


def _stack(speed: float = SPEED, extra: list[str] | None = None):
    try:
        from tests.test_vehicle_helpers import Stack
    except ImportError as exc:  # engineer E's helper
        pytest.skip(f"virtual vehicle stack not available: {exc}")
    return Stack(speed=speed, extra=extra)


class Gcs:
    """A plain pymavlink GCS on the vehicle's GCS link: commands and a sim-time track."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.mav = M.MAVLink(None, srcSystem=250, srcComponent=190)
        self.mav.robust_parsing = True
        self.vehicle = None
        self.track: list[tuple[float, float, float, float]] = []  # t_s, ENU
        self.armed = False
        self.ever_armed = False
        self.reached: set[int] = set()
        self.acks: dict[int, int] = {}

    def close(self) -> None:
        self.sock.close()

    def pump(self, wait_s: float = 0.02) -> None:
        r, _, _ = select.select([self.sock], [], [], wait_s)
        while r:
            data, addr = self.sock.recvfrom(65536)
            self.vehicle = addr
            for m in self.mav.parse_buffer(data) or []:
                t = m.get_type()
                if t == "LOCAL_POSITION_NED":
                    e = ned_to_enu((m.x, m.y, m.z))
                    self.track.append((m.time_boot_ms / 1000.0, *e))
                elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                    self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.ever_armed |= self.armed
                elif t == "MISSION_ITEM_REACHED":
                    self.reached.add(m.seq)
                elif t == "COMMAND_ACK":
                    self.acks[m.command] = m.result
            r, _, _ = select.select([self.sock], [], [], 0)

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(cmd, None)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.vehicle is not None:
                msg = M.MAVLink_command_long_message(1, 1, cmd, 0, *p)
                self.sock.sendto(msg.pack(self.mav), self.vehicle)
            t_next = time.monotonic() + 0.5
            while time.monotonic() < t_next:
                self.pump()
                if cmd in self.acks:
                    return self.acks[cmd]
        raise AssertionError(f"no COMMAND_ACK for {cmd}")


def _fly_auto_mission() -> tuple[list, set[int]]:
    stack = _stack()
    gcs = None
    try:
        url = f"udpin://127.0.0.1:{stack.gcs_remote}"
        rc = cli_main(["mission", "upload", str(STEP), "--connect", url, "--timeout", "20"])
        assert rc == 0, "upload failed"
        gcs = Gcs(stack.gcs_remote)
        end = time.monotonic() + 30.0
        result = None
        while time.monotonic() < end:  # until the pre-arm checks pass (estimator settled)
            gcs.pump(0.1)
            if gcs.vehicle is None:
                continue
            result = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if result == M.MAV_RESULT_ACCEPTED:
                break
            time.sleep(0.5)
        assert result == M.MAV_RESULT_ACCEPTED, f"arming refused ({result})"
        assert gcs.command(M.MAV_CMD_MISSION_START, 0.0, 0.0) == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 120.0
        while time.monotonic() < end:
            gcs.pump(0.05)
            if gcs.ever_armed and not gcs.armed:
                break
        assert gcs.ever_armed and not gcs.armed, "the mission did not end with a disarm"
        return gcs.track, gcs.reached
    finally:
        if gcs is not None:
            gcs.close()
        stack.close()


def _fly_offboard(log_dir: Path) -> list:
    """``autopilot fly step.yaml``; the track is the vehicle's own LOCAL_POSITION_NED (GCS
    link), as for AUTO.MISSION, so it includes the final AUTO.LAND after the hand-over.

    ``--lockstep-offboard``: the vehicle waits for each setpoint in sim time, so a loaded
    machine cannot trip PX4's offboard-loss failsafe; the plant then runs as fast as it can.
    """
    stack = _stack(speed=0.0, extra=["--lockstep-offboard"])
    gcs = Gcs(stack.gcs_remote)
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            gcs.pump(0.05)

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    try:
        url = f"udpin:127.0.0.1:{stack.offboard_remote}"
        rc = cli_main(["fly", str(STEP), "--connect", url, "--log", str(log_dir), "--json"])
        time.sleep(0.5)
    finally:
        stop.set()
        th.join(5.0)
        gcs.close()
        stack.close()
    assert rc == 0, f"autopilot fly exited {rc} (0 = landed and disarmed)"
    assert (log_dir / "flight.csv").is_file() and (log_dir / "summary.json").is_file()
    assert gcs.ever_armed and not gcs.armed
    return gcs.track


def _check_step_track(track, label: str) -> None:
    assert track, f"{label}: no track"
    top = max(track, key=lambda p: p[3])
    assert top[3] == pytest.approx(5.0, abs=0.5), f"{label}: highest point {top}"
    near = [
        p for p in track if abs(p[1] - 1) < 0.25 and abs(p[2] - 1) < 0.25 and abs(p[3] - 5) < 0.25
    ]
    span = (max(p[0] for p in near) - min(p[0] for p in near)) if near else 0.0
    assert span > 15.0, f"{label}: held the step target for only {span:.1f} s"
    last = track[-1]
    assert abs(last[1] - 1) < 0.4 and abs(last[2] - 1) < 0.4 and last[3] < 0.3, (
        f"{label}: ended at {last}, expected landed at (1, 1)"
    )


def plot_tracks(auto, offboard, path: str | Path) -> None:
    """Both tracks of step.yaml: x, y, z against time and a 3-D view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 6.5))
    t0a = next((p[0] for p in auto if p[3] > 0.05), auto[0][0])
    t0o = next((p[0] for p in offboard if p[3] > 0.05), offboard[0][0])
    for k, name in enumerate(("x east", "y north", "z up")):
        ax = fig.add_subplot(3, 2, 2 * k + 1)
        ax.plot(
            [p[0] - t0a for p in auto], [p[k + 1] for p in auto], label="AUTO.MISSION (PX4-like)"
        )
        ax.plot([p[0] - t0o for p in offboard], [p[k + 1] for p in offboard],
                label="OFFBOARD (SMC-NN daemon)")  # fmt: skip
        ax.set_ylabel(f"{name} [m]")
        ax.grid(True)
        if k == 0:
            ax.legend(fontsize=8)
        if k == 2:
            ax.set_xlabel("time since lift-off [s]")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot([p[1] for p in auto], [p[2] for p in auto], [p[3] for p in auto], label="AUTO.MISSION")
    ax3.plot([p[1] for p in offboard], [p[2] for p in offboard], [p[3] for p in offboard],
             label="OFFBOARD")  # fmt: skip
    ax3.set_xlabel("x east [m]")
    ax3.set_ylabel("y north [m]")
    ax3.set_zlabel("z up [m]")
    ax3.legend(fontsize=8)
    fig.suptitle("config/missions/step.yaml on the virtual vehicle: uploaded vs offboard")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def test_step_uploaded_and_flown_in_auto_mission(tmp_path):
    track, reached = _fly_auto_mission()
    _check_step_track(track, "AUTO.MISSION")
    assert 4 in reached, f"MISSION_ITEM_REACHED seen for {sorted(reached)}"
    out = os.environ.get("MISSION_TRACKS_PNG")
    if out:
        offboard = _fly_offboard(tmp_path / "off")
        _check_step_track(offboard, "OFFBOARD")
        plot_tracks(track, offboard, out)


def test_step_flown_offboard_by_daemon(tmp_path):
    _check_step_track(_fly_offboard(tmp_path / "off"), "OFFBOARD")
