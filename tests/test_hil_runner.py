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


def test_silent_autopilot_freezes_sim_time_and_frame_is_resent(quad_config, caplog):
    caplog.set_level(logging.WARNING, "sitl_plant.hil")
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
        silent_lines = [r for r in caplog.records if "silent autopilot (x" in r.getMessage()]
        assert 1 <= len(silent_lines) < plant.stats.lockstep_timeouts  # logged <= 1/s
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
    # booting is paced at the speed factor (here 4): 0.2 s sim takes >= 0.05 s wall; no
    # upper bound: a loaded machine is slower, and the sim-time checks above are the test
    assert wall > 0.04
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
    # GIVEN a plant told to accept system 1 only (--autopilot-sysid 1)
    ap = codec.ScriptedAutopilot([1.0] * 4, armed=True, boot_us=0, system_id=7)
    plant, _ = make_plant(quad_config, ap, duration_s=0.1, speed=10.0, autopilot_system_id=1)
    plant.run()
    # THEN an autopilot speaking as system 7 is ignored and the vehicle stays on the ground
    assert plant.stats.wrong_system > 0
    assert plant.phase == "boot" and plant.stats.physics_periods == 0


def test_autopilot_system_id_is_learned_from_its_first_heartbeat(quad_config):
    # GIVEN the default plant (autopilot_system_id 0 = learn) and an autopilot that is
    # system 3 (PX4 instance 2), greeting as PX4 does: SET_MESSAGE_INTERVAL, then HEARTBEAT
    ap = codec.ScriptedAutopilot([0.6] * 4, armed=True, boot_us=0, system_id=3)
    intruder = codec.HilEncoder(9, 1)
    sent = []

    def feed(data):
        out = ap.feed(data)
        if ap.answered > 10:  # once locked, another system tries to drive the motors
            out.append(intruder.hil_actuator_controls(ap.last_sensor_usec, [0.0] * 4, False))
            sent.append(1)
        return out

    plant, transport = make_plant(quad_config, ap, duration_s=0.5)
    transport._peer = feed
    assert plant.autopilot_sysid is None
    plant.run()
    # THEN it locks to system 3, flies on its commands (0.6 > hover: it climbs) ...
    assert plant.autopilot_sysid == 3
    assert plant.phase == "lockstep" and plant.stats.physics_periods > 100
    assert plant.state.pos_enu_m[2] > 0.0
    # ... the SET_MESSAGE_INTERVAL that came before the HEARTBEAT was kept and answered
    assert (511, 0) in ap.command_acks
    # ... and system 9's disarmed commands are counted and ignored
    assert sent and plant.stats.wrong_system == len(sent)
    assert min(plant.rotor_cmd.omega_rpm) > 0.0


def test_autopilot_system_id_is_learned_from_hil_actuator_controls(quad_config):
    # GIVEN an autopilot that never sends a HEARTBEAT, only HIL_ACTUATOR_CONTROLS
    ap = codec.ScriptedAutopilot([0.6] * 4, armed=True, boot_us=0, system_id=5)

    def feed(data):
        return [b for b in ap.feed(data) if b[7:10] == bytes((93, 0, 0))]  # msg id 93 only

    plant, transport = make_plant(quad_config, ap, duration_s=0.2)
    transport._peer = feed
    plant.run()
    assert plant.autopilot_sysid == 5 and plant.stats.physics_periods > 0
    assert plant.stats.wrong_system == 0


def test_cli_autopilot_sysid_defaults_to_learning():
    ap = codec.ScriptedAutopilot(boot_us=0, system_id=4)
    args, plant = cli_plant(["--speed", "0", "--duration", "0.05"], ap)
    assert args.autopilot_sysid == 0 and plant.cfg.autopilot_system_id == 0
    plant.run()
    assert plant.autopilot_sysid == 4
    args, plant = cli_plant(["--autopilot-sysid", "1", "--speed", "0", "--duration", "0.05"], ap)
    assert plant.autopilot_sysid == 1


def test_autopilot_system_id_out_of_range_is_refused():
    with pytest.raises(ValueError, match="autopilot_system_id"):
        RunnerConfig(autopilot_system_id=256)


def test_set_message_interval_is_honoured_and_acked(quad_config):
    ap = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=0)  # asks 5000 us
    plant, _ = make_plant(quad_config, ap, duration_s=1.0)
    plant.run()
    assert (511, 0) in ap.command_acks  # ACCEPTED
    assert 190 <= ap.state_count <= 201  # 200 Hz
    assert ap.gps_count == 10  # 10 Hz
    # 1 Hz from t = 4 ms (one in this run), plus one in answer to the autopilot's first message
    assert ap.heartbeats == 2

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


# ----------------------------------------------------------------------------- CLI options
def cli_plant(argv, ap):
    """``sitl-plant run --autopilot external ARGV`` built in process on a CallbackTransport."""
    from autopilot.cli_dispatch import build_parser
    from sitl_plant.cli import SUBCOMMANDS
    from sitl_plant.commands.run import build_plant

    args = build_parser("sitl-plant", "t", SUBCOMMANDS).parse_args(
        ["run", "--autopilot", "external", *argv]
    )
    return args, build_plant(args, CallbackTransport(ap.feed))


def test_cli_link_defaults():
    ap = codec.ScriptedAutopilot()
    args, _ = cli_plant(["--speed", "0"], ap)
    assert (args.hil_udp, args.hil_tcp) == ("127.0.0.1:14560", None)
    args, _ = cli_plant(["--hil-tcp"], ap)
    assert args.hil_tcp == "4560"  # --hil-tcp alone: PX4's stock port
    args, _ = cli_plant(["--hil-tcp", "4561"], ap)
    assert args.hil_tcp == "4561"


def test_cli_options_reach_the_plant():
    # GIVEN an X airframe with PX4's quad-X order, a home, an initial position, a seed
    argv = ["--set", "airframe.geometry=x", "--motor-order", "px4_quad_x", "--sensors", "ideal",
            "--initial-pos", "1,2,3", "--home-lat", "10", "--home-lon", "20", "--home-alt", "100",
            "--speed", "0", "--duration", "0.2", "--seed", "5"]  # fmt: skip
    ap = codec.ScriptedAutopilot([0.1, 0.2, 0.3, 0.4], armed=True, boot_us=0)
    _, plant = cli_plant(argv, ap)
    plant.run()
    assert plant.cfg.motor_order == (0, 2, 1, 3) and plant.cfg.speed == 0.0
    motor = plant.motor
    # output 0 FR -> rotor 1, 1 RL -> rotor 3, 2 FL -> rotor 2, 3 RR -> rotor 4
    want = [motor.omega_from_throttle(float(np.float32(u))) for u in (0.1, 0.3, 0.2, 0.4)]
    assert plant.rotor_cmd.omega_rpm == pytest.approx(want)
    # the fix and the ground truth are at home + initial position (ENU 1 E, 2 N, 3 U);
    # an autopilot that is still booting keeps the vehicle there
    ap = codec.ScriptedAutopilot(boot_us=10**9)
    _, plant = cli_plant(argv, ap)
    plant.run()
    assert ap.last_gps.alt_msl_m == pytest.approx(103.0, abs=1e-3)
    assert ap.last_gps.lat_deg == pytest.approx(10.0 + math.degrees(2.0 / 6378137.0), abs=1e-6)
    assert ap.last_gps.lon_deg > 20.0
    assert ap.last_state.lat == round(ap.last_gps.lat_deg * 1e7)
    # a "+" preset on an X airframe is refused with a message naming both
    with pytest.raises(ValueError, match="thesis_plus.*'x'"):
        cli_plant(["--set", "airframe.geometry=x", "--motor-order", "thesis_plus"], ap)


def test_cli_seed_and_profile_set_the_noise():
    def first_accel(*argv):
        ap = codec.ScriptedAutopilot(boot_us=10**9)
        _, plant = cli_plant(["--speed", "0", "--duration", "0.02", *argv], ap)
        plant.run()
        return ap.last_sensor.accel_frd_m_s2

    assert first_accel("--seed", "1") == first_accel("--seed", "1")  # reproducible
    assert first_accel("--seed", "1") != first_accel("--seed", "2")
    assert first_accel("--sensors", "ideal", "--seed", "1") == pytest.approx((0.0, 0.0, -9.81))


def test_each_kind_of_bad_input_is_counted_and_logged_at_most_once_per_second(quad_config, caplog):
    ap = codec.ScriptedAutopilot([float("nan"), 3.0, 0.2, 0.2], armed=True, boot_us=0)
    intruder = codec.HilEncoder(9, 1)  # wrong system id
    transport_box = []

    def feed(data):
        out = ap.feed(data)
        if ap.last_sensor is None:
            return out
        transport_box[0].counters.foreign_datagrams += 1  # a second peer's datagram
        return out + [
            b"\xfd\x09garbage",
            codec.HilEncoder(1, 1).hil_sensor(1, ap.last_sensor),  # wrong message type
            intruder.hil_actuator_controls(1, [1.0] * 4, True),
        ]

    plant, transport = make_plant(quad_config, ap, duration_s=0.4)
    transport_box.append(transport)
    transport._peer = feed
    with caplog.at_level(logging.INFO, "sitl_plant.hil"):
        t0 = time.monotonic()
        plant.run()
        wall_s = time.monotonic() - t0
    st = plant.stats
    kinds = {
        "undecodable input": st.bad_frames,
        "unexpected message": st.unexpected_messages,
        "wrong system id": st.wrong_system,
        "non-finite controls": st.nonfinite_controls,
        "controls out of range": st.out_of_range_controls,
        "foreign datagrams": st.foreign_datagrams,
    }
    msgs = [r.getMessage() for r in caplog.records]
    for kind, count in kinds.items():
        assert count >= 50, kind  # every one counted ...
        lines = [m for m in msgs if m.startswith(kind + " (x")]
        assert 1 <= len(lines) <= math.floor(wall_s) + 1, (kind, lines)  # ... logged <= 1/s
    # and none of it moved the vehicle off its lockstep schedule or out of limits
    assert st.lockstep_answers == st.physics_periods == 99
    assert max(plant.rotor_cmd.omega_rpm) <= quad_config.airframe.motor.omega_max_rpm


def test_lockstep_is_paced_by_speed(quad_config):
    ap = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=0)
    plant, _ = make_plant(quad_config, ap, duration_s=0.5, speed=5.0)
    t0 = time.monotonic()
    plant.run()
    wall_s = time.monotonic() - t0
    assert plant.phase == "lockstep" and plant.stats.physics_periods > 100
    # never faster than 5 x real time (0.5 sim-s >= 0.1 wall-s); unpaced it takes ~0.02 s
    assert wall_s >= 0.5 / 5.0 * 0.95


@pytest.mark.parametrize(("interval_us", "lo", "hi"), [(-1, 0, 0), (0, 49, 51), (100_000, 10, 11)])
def test_set_message_interval_off_default_and_slow(quad_config, interval_us, lo, hi):
    ap = codec.ScriptedAutopilot([0.0] * 4, armed=False, boot_us=0)
    ap._greeted = True  # instead of PX4's 5000 us, it asks for interval_us
    request = codec.HilEncoder(1, 1).set_message_interval(115, interval_us)
    plant, transport = make_plant(quad_config, ap, duration_s=1.0)
    transport.inject(request)
    plant.run()
    assert (511, 0) in ap.command_acks
    # (+ the one frame sent before the request arrived)
    assert lo <= ap.state_count - 1 <= hi
    assert ap.state_count == plant.stats.state_frames


def test_cli_home_reaches_the_virtual_pixhawk_too():
    # GIVEN `sitl-plant run` with a non-default home
    import sitl_plant.vehicle.runner as vehicle
    from autopilot.cli_dispatch import build_parser
    from sitl_plant.cli import SUBCOMMANDS
    from sitl_plant.commands.run import vehicle_options

    args = build_parser("sitl-plant", "t", SUBCOMMANDS).parse_args(
        ["run", "--home-lat", "10.5", "--home-lon", "20.25", "--home-alt", "100"]
    )
    # WHEN the vehicle's arguments are built THEN both sides share one home
    vns = vehicle_options(args, vehicle, "thesis_plus")
    assert (vns.home_lat, vns.home_lon, vns.home_alt) == (10.5, 20.25, 100.0)
