"""Plant runner in process (no sockets): lockstep, boot, timeouts, bad input."""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np
import pytest

from autopilot.types import RotorCommand
from sitl_plant.dynamics import PlantParams, initial_state, step
from sitl_plant.hil import codec
from sitl_plant.hil.runner import HilPlant, RunnerConfig, _OncePerSecond
from sitl_plant.hil.transport import CallbackTransport
from sitl_plant.sensors import PROFILES, SensorConfig, SensorSuite

pytestmark = pytest.mark.timeout(60)


def make_plant(quad_config, ap, *, z=0.0, hover=False, profile="ideal", on_period=None, **cfg):
    params = PlantParams(quad_config.airframe)
    state = initial_state((0.0, 0.0, z), hover=hover, params=params)
    sensors = SensorSuite(PROFILES[profile], SensorConfig(), np.random.default_rng(0))
    cfg.setdefault("speed", 0.0)
    transport = CallbackTransport(ap.feed)
    plant = HilPlant(
        params, state, sensors, quad_config.airframe.motor, transport, RunnerConfig(**cfg),
        on_period=on_period,
    )  # fmt: skip
    return plant, transport


def test_lockstep_one_physics_period_per_actuator_message(quad_config):
    ap = codec.ScriptedAutopilot([0.6] * 4, armed=True, boot_us=50_000)
    periods = []
    plant, _ = make_plant(
        quad_config, ap, duration_s=1.0, on_period=lambda t, s, c: periods.append((t, s.t_s))
    )
    assert plant.run() == 0
    st = plant.stats
    # GIVEN PX4-like boot: 50 ms of free-running frames before the first answer
    boot_frames = math.ceil(50_000 / 4000)  # frames at 4 .. 52 ms go unanswered
    assert ap.answered == ap.sensor_count - boot_frames
    # THEN exactly one physics period per answer, and one answer per frame afterwards
    assert st.physics_periods == st.lockstep_answers == ap.answered == st.actuator_messages
    assert st.sensor_frames == ap.sensor_count == 250 - 1  # t = 4 ms .. 996 ms
    assert ap.non_increasing_time == 0  # time_usec strictly increasing
    assert ap.first_sensor_usec == 4000
    # sim time advances by exactly one period per frame
    assert [t for t, _ in periods] == [4000 * (k + 2) for k in range(len(periods))]
    assert all(s == pytest.approx(t * 1e-6) for t, s in periods)
    assert plant.state.pos_enu_m[2] > 0.0  # 0.6 is above hover: it took off


def test_lockstep_trajectory_equals_direct_integration(quad_config):
    # GIVEN a fixed command over the HIL link, WHEN the plant runs in lockstep,
    # THEN its trajectory is exactly the dynamics integrated offline with that command.
    u = quad_config.airframe.hover_throttle + 0.1
    ap = codec.ScriptedAutopilot([u] * 4, armed=True, boot_us=0)
    plant, _ = make_plant(quad_config, ap, duration_s=0.5, z=2.0, hover=True)
    plant.run()
    params = PlantParams(quad_config.airframe)
    s = initial_state((0.0, 0.0, 2.0), hover=True, params=params)
    w = quad_config.airframe.motor.omega_from_throttle(float(np.float32(u)))
    for _ in range(plant.stats.physics_periods * 4):
        s = step(params, s, RotorCommand((w, w, w, w)), 0.001)
    assert plant.state.pos_enu_m == pytest.approx(s.pos_enu_m, abs=1e-12)
    assert plant.state.vel_enu_m_s == pytest.approx(s.vel_enu_m_s, abs=1e-12)


def test_disarmed_stays_on_the_ground(quad_config):
    ap = codec.ScriptedAutopilot([1.0] * 4, armed=False)
    plant, _ = make_plant(quad_config, ap, duration_s=1.0)
    plant.run()
    assert plant.state.pos_enu_m == (0.0, 0.0, 0.0)
    assert plant.state.on_ground and plant.state.omega_rpm == (0.0, 0.0, 0.0, 0.0)
    assert plant.rotor_cmd.omega_rpm == (0.0, 0.0, 0.0, 0.0)


def test_takeoff_and_landing(quad_config):
    hover = quad_config.airframe.hover_throttle
    ap = codec.ScriptedAutopilot([hover + 0.1] * 4, armed=True, boot_us=0)
    peak = [0.0]

    def script(t_us, s, cmd):
        peak[0] = max(peak[0], s.pos_enu_m[2])
        if t_us >= 1_000_000:  # after 1 s climbing, descend at about 1 m/s
            u = hover + 0.05 * (-1.0 - s.vel_enu_m_s[2])
            ap.controls = [u] * 4

    plant, _ = make_plant(quad_config, ap, duration_s=8.0, on_period=script)
    plant.run()
    assert peak[0] > 1.0
    assert plant.state.on_ground and plant.state.pos_enu_m[2] == 0.0


def run_in_thread(plant):
    stop = threading.Event()
    th = threading.Thread(target=plant.run, args=(stop,), daemon=True)
    th.start()
    return stop, th


def test_silent_autopilot_freezes_sim_time_and_frame_is_resent(quad_config):
    ap = codec.ScriptedAutopilot([0.3] * 4, armed=True, boot_us=0)

    def go_silent(t_us, s, c):
        if t_us == 200_000:
            ap.silent = True

    plant, _ = make_plant(quad_config, ap, lockstep_timeout_s=0.05, on_period=go_silent)
    stop, th = run_in_thread(plant)
    try:
        deadline = time.monotonic() + 5.0
        while plant.stats.lockstep_timeouts < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        frozen = plant.time_usec
        periods = plant.stats.physics_periods
        time.sleep(0.2)
        # THEN: sim time and physics did not move while the autopilot was silent
        assert plant.time_usec == frozen == 200_000
        assert plant.stats.physics_periods == periods
        assert plant.stats.resent_frames >= 3
        assert ap.last_sensor_usec == frozen  # the same frame, re-sent
        # WHEN it answers again, lockstep resumes
        ap.silent = False
        deadline = time.monotonic() + 5.0
        while plant.time_usec < 400_000 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert plant.time_usec >= 400_000
    finally:
        stop.set()
        th.join(5.0)
    assert not th.is_alive()


def test_boot_free_runs_with_vehicle_at_rest(quad_config):
    ap = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=10**9)  # never answers
    plant, _ = make_plant(quad_config, ap, duration_s=0.2, z=3.0, speed=4.0)
    t0 = time.monotonic()
    plant.run()
    wall = time.monotonic() - t0
    assert plant.phase == "boot"
    assert plant.stats.physics_periods == 0
    assert plant.state.pos_enu_m == (0.0, 0.0, 3.0)  # held, not falling
    assert ap.sensor_count == 49 and ap.non_increasing_time == 0  # time kept advancing
    # booting is paced at >= real time (here speed 4): 0.2 s sim ~ 0.05 s wall
    assert 0.04 < wall < 1.0
    # at rest the accelerometer reads -g (held), not free fall
    assert ap.last_sensor.accel_frd_m_s2[2] == pytest.approx(-9.81, abs=1e-6)


def test_nan_and_out_of_range_controls_never_leave_motor_limits(quad_config):
    motor = quad_config.airframe.motor
    ap = codec.ScriptedAutopilot([float("nan"), 7.0, -3.0, 0.5], armed=True, boot_us=0)
    cmds = []
    plant, _ = make_plant(quad_config, ap, duration_s=0.2, on_period=lambda t, s, c: cmds.append(c))
    plant.run()
    assert plant.stats.nonfinite_controls == plant.stats.actuator_messages > 0
    assert plant.stats.out_of_range_controls == 2 * plant.stats.actuator_messages
    lock = [c for c in cmds if c.omega_rpm != (0.0, 0.0, 0.0, 0.0)]
    assert lock
    for c in lock:
        assert c.omega_rpm == pytest.approx(
            (motor.omega_min_rpm, motor.omega_max_rpm, motor.omega_min_rpm,
             motor.omega_from_throttle(0.5))
        )  # fmt: skip


def test_garbage_and_unexpected_messages_are_counted(quad_config):
    ap = codec.ScriptedAutopilot([0.2] * 4, armed=True, boot_us=0)
    enc = codec.HilEncoder(1, 1)

    def feed(data):
        out = ap.feed(data)
        if ap.last_sensor is None:
            return out
        return out + [b"\x00\x01garbage", enc.hil_sensor(1, ap.last_sensor)]

    plant, transport = make_plant(quad_config, ap, duration_s=0.1)
    transport._peer = feed
    plant.run()
    assert plant.stats.bad_frames > 0
    assert plant.stats.unexpected_messages > 0  # a HIL_SENSOR sent to the plant
    assert plant.stats.lockstep_answers == plant.stats.physics_periods > 0


def test_wrong_system_id_is_ignored(quad_config):
    ap = codec.ScriptedAutopilot([1.0] * 4, armed=True, boot_us=0, system_id=7)
    plant, _ = make_plant(quad_config, ap, duration_s=0.1, speed=10.0)
    plant.run()
    assert plant.stats.wrong_system > 0
    assert plant.phase == "boot" and plant.stats.physics_periods == 0


def test_set_message_interval_is_honoured_and_acked(quad_config):
    ap = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=0)  # asks 5000 us
    plant, _ = make_plant(quad_config, ap, duration_s=1.0)
    plant.run()
    assert (511, 0) in ap.command_acks  # ACCEPTED
    assert 190 <= ap.state_count <= 201  # 200 Hz
    assert ap.gps_count == 10  # 10 Hz
    assert ap.heartbeats >= 1

    ap2 = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=0)
    ap2._greeted = True  # an autopilot that never asks: default 50 Hz
    plant2, _ = make_plant(quad_config, ap2, duration_s=1.0)
    plant2.run()
    assert 49 <= ap2.state_count <= 51


def test_realtime_mode_stops_motors_after_actuator_timeout(quad_config):
    hover = quad_config.airframe.hover_throttle
    ap = codec.ScriptedAutopilot([hover + 0.2] * 4, armed=True, boot_us=0)
    cmds = []

    def record(t_us, s, c):
        cmds.append((t_us, c))
        if t_us >= 300_000:
            ap.silent = True

    plant, _ = make_plant(
        quad_config, ap, lockstep=False, speed=10.0, duration_s=0.8, on_period=record
    )
    plant.run()
    assert plant.phase == "realtime"
    running = [t for t, c in cmds if c.omega_rpm[0] > 0.0]
    stopped_after = [t for t, c in cmds if t > 300_000 and c.omega_rpm == (0.0,) * 4]
    assert running and max(running) <= 300_000 + 200_000 + 4000
    assert stopped_after and min(stopped_after) >= 300_000 + 200_000
    assert plant.stats.actuator_timeouts == 1


def test_once_per_second_logging(caplog):
    now = [0.0]
    warn = _OncePerSecond(logging.getLogger("t"), lambda: now[0])
    with caplog.at_level(logging.WARNING, "t"):
        for k in range(100):
            now[0] = k * 0.01
            warn("bad", "x")
        now[0] = 1.0
        warn("bad", "x")
        warn("other", "y")
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 3
    assert "x100" in msgs[1]  # the events since the last line, this one included


def test_config_is_validated():
    with pytest.raises(ValueError, match="divide"):
        RunnerConfig(physics_dt_s=0.003)
    with pytest.raises(ValueError, match="lockstep"):
        RunnerConfig(lockstep=False, speed=0.0)
    assert RunnerConfig().substeps == 4
    assert math.isfinite(RunnerConfig().speed)


def test_one_datagram_per_frame_with_hil_sensor_last(quad_config):
    ap = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=0)
    seen: list[list[int]] = []

    def peer(data):
        seen.append([m.get_msgId() for m in codec.HilDecoder().datagram(data).messages])
        return ap.feed(data)

    plant, transport = make_plant(quad_config, ap, duration_s=0.2)
    transport._peer = peer
    plant.run()
    frames = [ids for ids in seen if 107 in ids]
    assert len(frames) == plant.stats.sensor_frames == len(seen) - len(ap.command_acks) - 1
    assert all(ids[-1] == 107 and ids.count(107) == 1 for ids in frames)
    assert any(113 in ids for ids in frames) and any(115 in ids for ids in frames)
    assert frames[0][:3] == [113, 115, 0]  # GPS, ground truth, heartbeat, then HIL_SENSOR
