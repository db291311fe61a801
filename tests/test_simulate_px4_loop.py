"""The product loop in process: position loop -> SET_ATTITUDE_TARGET -> PX4 inner-loop model.

Closed loop on the plant with ideal sensors; the thesis loop (``loop="own"``) is covered
by tests/test_simulate.py and tests/test_reproduction.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.config import load_quad_config
from autopilot.frames import quat_from_euler_zyx
from sitl_plant import dynamics
from sitl_plant.hil.codec import rotor_command
from sitl_plant.scenario import load_scenario
from sitl_plant.simulate import simulate
from sitl_plant.vehicle.attitude import Px4InnerLoopControl
from sitl_plant.vehicle.offboard import AttitudeTarget


@pytest.fixture(scope="module")
def cfg():
    return load_quad_config()


def _step_response(cfg, geometry: str, roll_deg: float, seconds: float = 1.5):
    """Roll step of the PX4 model on the plant (250 Hz inner loop, 1 kHz plant)."""
    from autopilot.types import ActuatorControls

    c = load_quad_config(None, [f"airframe.geometry={geometry}"])
    order = (0, 1, 2, 3) if geometry == "plus" else (0, 2, 1, 3)
    params = dynamics.PlantParams(c.airframe)
    st = dynamics.initial_state((0.0, 0.0, 5.0), 0.0, hover=True, params=params)
    loop = Px4InnerLoopControl(c, order)
    tgt = AttitudeTarget(
        quat_from_euler_zyx(math.radians(roll_deg), 0.0, 0.0), (0.0, 0.0, 0.0),
        c.airframe.hover_throttle,
    )  # fmt: skip
    t_log, roll, motors = [], [], []
    rc = None
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        if k % 4 == 0:
            vs = dynamics.to_vehicle_state(st)
            m = loop.motor_outputs(t, vs, tgt)
            motors.append(m)
            rc = rotor_command(ActuatorControls(t, m, True), order, c.airframe.motor)
            t_log.append(t)
            roll.append(math.degrees(vs.euler_rad[0]))
        st = dynamics.step(params, st, rc, 1e-3)
    return np.array(t_log), np.array(roll), np.array(motors)


@pytest.mark.parametrize("geometry", ["plus", "x"])
def test_px4_model_holds_a_roll_step_on_the_thesis_plant(cfg, geometry):
    # GIVEN hover WHEN a 10 deg roll target THEN PX4's default gains settle it without
    # overshoot on the thesis rotors (76 ms lag), rising (10-90 %) in 0.1-0.4 s
    t, roll, motors = _step_response(cfg, geometry, 10.0)
    assert np.all((motors >= 0.0) & (motors <= 1.0))
    t10 = t[np.argmax(roll >= 1.0)]
    t90 = t[np.argmax(roll >= 9.0)]
    assert 0.1 < t90 - t10 < 0.4
    assert roll.max() < 10.5
    assert abs(roll[-1] - 10.0) < 0.3


def test_loop_px4_flies_the_step(cfg):
    scen = load_scenario("step", ["duration_s=8.0"])
    r = simulate(scen, cfg, "smc-nn", loop="px4")
    assert r.status == "ok" and r.loop == "px4"
    m = r.metrics
    # the hold before the step is exact with ideal sensors; the vehicle then follows
    assert np.abs(r.log.pos_enu_m[r.log.t_s < r.onset_s] - r.hold_enu_m).max() < 0.01
    for ax in "xyz":
        assert m.axes[ax].overshoot_pct < 5.0
    assert abs(r.log.pos_enu_m[-1, 2] - r.log.ref_pos_enu_m[-1, 2]) < 0.05
    assert np.isfinite(r.log.torque_flu_n_m).all()


def test_loop_px4_is_not_the_own_loop(cfg):
    # the same controller flies a different trajectory behind PX4's inner loop (its own
    # attitude SMC and mixer are bypassed): the paths part by centimetres during the step
    scen = load_scenario("step", ["duration_s=4.0"])
    own = simulate(scen, cfg, "smc", loop="own").log
    px4 = simulate(scen, cfg, "smc", loop="px4").log
    assert own.t_s[1] - own.t_s[0] == pytest.approx(0.001)  # 1 kHz control
    assert px4.t_s[1] - px4.t_s[0] == pytest.approx(0.01)  # 100 Hz offboard stream
    x_own = np.interp(px4.t_s, own.t_s, own.pos_enu_m[:, 0])
    assert np.abs(px4.pos_enu_m[:, 0] - x_own).max() > 0.01


def test_loop_px4_heavier_plant_costs_thrust(cfg):
    # the vehicle reports the nominal MPC_THR_HOVER: 30 % heavier, z sags at first
    scen = load_scenario("step", ["duration_s=4.0", "world.mass_scale=1.3"])
    r = simulate(scen, cfg, "pid", loop="px4")
    assert r.status == "ok"
    assert r.log.pos_enu_m[r.log.t_s < r.onset_s, 2].min() < r.hold_enu_m[2] - 0.02


def test_unknown_loop(cfg):
    with pytest.raises(ValueError, match="loop"):
        simulate(load_scenario("step"), cfg, "smc", loop="ardupilot")


@pytest.mark.parametrize("loop", ["own", "px4"])
def test_default_sensors_feed_the_virtual_pixhawk_estimator(cfg, loop):
    # GIVEN the default noise profile WHEN flying in process THEN the controller acts on
    # the estimator's output (not the truth): the logged state is noisy, the flight holds
    scen = load_scenario("step", ["duration_s=3.0", "world.sensors=default"])
    r = simulate(scen, cfg, "smc-nn", loop=loop)
    assert r.status == "ok"
    ideal = simulate(load_scenario("step", ["duration_s=3.0"]), cfg, "smc-nn", loop=loop)
    hold = r.log.t_s < r.onset_s
    assert np.abs(ideal.log.pos_enu_m[ideal.log.t_s < ideal.onset_s] - r.hold_enu_m).max() < 1e-3
    err = np.abs(r.log.pos_enu_m[hold] - r.hold_enu_m).max()
    assert 1e-3 < err < 0.5
    # reproducible with the seed, different with another
    again = simulate(scen, cfg, "smc-nn", loop=loop)
    assert np.array_equal(again.log.pos_enu_m, r.log.pos_enu_m)
    other = simulate(load_scenario("step", ["duration_s=3.0", "world.sensors=default",
                                            "world.seed=7"]), cfg, "smc-nn", loop=loop)  # fmt: skip
    assert not np.array_equal(other.log.pos_enu_m, r.log.pos_enu_m)
