"""The in-process closed loop: one readable loop, top to bottom, in two variants.

``loop="own"`` (default; the thesis reproduction, Table 4.3)::

    environment -> plant -> state -> reference -> controller -> allocation -> plant

``loop="px4"`` (the product loop: what ``autopilot fly`` flies through PX4)::

    environment -> plant -> state -> reference -> position loop
        -> SET_ATTITUDE_TARGET (the daemon's conversion: tilt/thrust limits, its adaptive
           thrust map calibrated by the vehicle's MPC_THR_HOVER, in-flight hover estimate)
        -> the vehicle parses it (:func:`sitl_plant.vehicle.offboard.parse_set_attitude_target`)
        -> PX4 v1.14 inner loop (:mod:`sitl_plant.px4_model`, as the virtual Pixhawk)
        -> motor commands [0, 1] -> the plant's HIL motor mapping -> plant

With ``world.sensors`` other than "ideal" both loops see the virtual Pixhawk's estimate
instead of the truth (:class:`StateObserver`: the plant's sensors at
``world.sensor_rate_hz`` and 10 Hz GPS into :class:`sitl_plant.vehicle.estimator.Estimator`,
aligned and converged on the hovering vehicle, held, before the run starts).

In the product loop the position loop runs at ``scenario.offboard_rate_hz`` (the
daemon's 100 Hz) and the inner loop at ``scenario.inner_rate_hz`` (PX4 SITL's 250 Hz),
each holding its output in between; the setpoint takes effect at once (no link latency).
The vehicle's MPC_THR_HOVER is the nominal airframe's hover throttle, as the virtual
Pixhawk reports it (so a heavier plant costs the daemon a thrust error, as over MAVLink).

The plant steps at ``plant_dt_s`` (1 ms); the controller runs every
``round(1 / (control_rate_hz * plant_dt_s))`` plant steps (the control period is rounded to
a whole number of plant steps: 300 Hz runs at 333 Hz) and its rotor command is held in
between (zero-order hold). The simulation starts ``lead_s`` before the mission's step
(or path) onset, hovering at the point the mission holds just before it, so the first
``lead_s`` seconds are the "position held just before" of the metrics.

This module is pure (no clock, no I/O, deterministic): callers that want the wall time
measure it around :func:`simulate`. It ends with an explicit :attr:`SimResult.status`:

``"ok"``
    ran to the end;
``"diverged"``
    a non-finite state, a position error above ``DIVERGED_ERROR_M`` or a tilt past 90 deg;
``"invalid_command"``
    the controller returned ``valid=False`` (the loop stops; the last command held is the
    allocator's safe minimum).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from autopilot.config import QuadConfig
from autopilot.control.allocation import MOTOR_ORDER_GEOMETRY, MOTOR_ORDERS, Allocator
from autopilot.control.base import Cascade
from autopilot.control.registry import make_controller
from autopilot.frames import quat_rotate_inverse
from autopilot.metrics import FlightMetrics, flight_metrics
from autopilot.mission.reference import MissionReference
from autopilot.types import ActuatorControls, ControlOutput, RotorCommand, TorqueCommand
from sitl_plant import dynamics
from sitl_plant.scenario import Scenario, build_environment, build_plant_params

#: The two closed loops (see the module docstring).
LOOPS = ("own", "px4")
#: Shortest and longest estimator pre-roll on the held vehicle before a run [s].
ESTIMATOR_PREROLL_MIN_S = 10.0
ESTIMATOR_PREROLL_MAX_S = 60.0


class StateObserver:
    """What the controller sees: the true state, or the virtual Pixhawk's estimate.

    ``observe(k, t_s, state)`` is called every plant step ``k`` that needs a state; with
    sensors it samples them every ``ratio`` plant steps (updating the estimate) and
    returns the newest estimate in between (zero-order hold, as a 250 Hz autopilot).
    The estimate's time is replaced by the simulation time ``t_s``.
    """

    def __init__(self, scenario: Scenario, params: dynamics.PlantParams, state) -> None:
        w = scenario.world
        self.ideal = w.sensors == "ideal"
        self._vs = None
        if self.ideal:
            return
        from sitl_plant.sensors import PROFILES, SensorConfig, SensorSuite
        from sitl_plant.vehicle.estimator import Estimator, EstimatorConfig

        self.ratio = max(1, round(1.0 / (w.sensor_rate_hz * scenario.plant_dt_s)))
        period = self.ratio * scenario.plant_dt_s
        sc = SensorConfig()
        self.suite = SensorSuite(PROFILES[w.sensors], sc, np.random.default_rng(w.seed), period)
        self.est = Estimator(
            EstimatorConfig(
                home_lat_deg=sc.home_lat_deg, home_lon_deg=sc.home_lon_deg, home_alt_m=sc.home_alt_m
            )
        )
        self.params = params
        # pre-roll: the vehicle held at its start (rest, rotors carrying the weight) until
        # the estimate is valid, so the run starts with a converged estimator
        self.t0 = 0.0
        held = dynamics.PlantState(**{**_state_fields(state), "vel_enu_m_s": (0.0, 0.0, 0.0)})
        t = 0.0
        while t < ESTIMATOR_PREROLL_MAX_S:
            self._sample(t, held)
            out = self.est.output()
            if out.position_valid and out.velocity_valid and t >= ESTIMATOR_PREROLL_MIN_S:
                break
            t += period
        if t >= ESTIMATOR_PREROLL_MAX_S:
            raise ValueError(
                f"estimator not valid after {ESTIMATOR_PREROLL_MAX_S:g} s of pre-roll "
                f"(sensors {w.sensors!r})"
            )
        self.t0 = t + period  # sensor clock = sim time + t0

    def _sample(self, t_sensor: float, state) -> None:
        from sitl_plant.sensors import Truth

        vs = dynamics.to_vehicle_state(state)
        truth = Truth(
            t_sensor,
            vs.pos_enu_m,
            vs.vel_enu_m_s,
            vs.q_flu_to_enu,
            vs.rate_flu_rad_s,
            dynamics.specific_force_flu(self.params, state),
        )
        fix = self.suite.gps(truth)
        if fix is not None:
            self.est.update_gps(fix)
        self.est.update_sensors(self.suite.sample(truth))

    def observe(self, k: int, t_s: float, state):
        """The state the controller acts on at plant step ``k`` (sim time ``t_s``)."""
        if self.ideal:
            return dynamics.to_vehicle_state(state)
        if k % self.ratio == 0 or self._vs is None:
            self._sample(t_s + self.t0, state)
            vs = self.est.output().to_vehicle_state()
            self._vs = dataclasses.replace(vs, t_s=t_s)
        return self._vs


def _state_fields(state) -> dict:
    return {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}


#: Position error [m] beyond which a run is declared diverged.
DIVERGED_ERROR_M = 50.0


@dataclass(frozen=True)
class SimLog:
    """Everything logged at the control rate (N samples). Frames and units in names.

    Attributes
    ----------
    t_s : ndarray (N,)
        Simulation time [s] (0 = start; the onset is at ``SimResult.onset_s``).
    pos_enu_m, vel_enu_m_s, acc_enu_m_s2 : ndarray (N, 3)
        True position, velocity, acceleration (ENU).
    q_flu_to_enu : ndarray (N, 4)
        Attitude quaternion (w, x, y, z), FLU -> ENU.
    vel_flu_m_s : ndarray (N, 3)
        Body velocities (u, v, w) [m/s] (Fig. 4.8).
    euler_rad : ndarray (N, 3)
        (phi, theta, psi) [rad] (Fig. 4.7).
    rate_flu_rad_s : ndarray (N, 3)
        Body rates (p, q, r) [rad/s] (Fig. 4.9).
    ref_pos_enu_m, ref_vel_enu_m_s : ndarray (N, 3)
        Reference position / velocity (ENU).
    ref_yaw_rad : ndarray (N,)
        psi_d [rad].
    att_ref_rad : ndarray (N, 3)
        Attitude reference sent to the attitude loop (phi_d, theta_d, psi_d) [rad].
    att_ref_rate_rad_s, att_ref_acc_rad_s2 : ndarray (N, 3)
        Its first and second derivatives [rad/s], [rad/s^2] (feed-forward of eq. 3.10-3.12).
    thrust_n : ndarray (N,)
        U1 [N] commanded.
    torque_flu_n_m : ndarray (N, 3)
        (U2, U3, U4) [N m] commanded (Fig. 4.10).
    omega_cmd_rpm, omega_rpm : ndarray (N, 4)
        Allocated rotor command and actual rotor speeds [rpm].
    saturated : ndarray (N,) bool
        Allocation gave up part of the demand.
    internals : dict[str, ndarray (N,)]
        Controller internals (alpha_x, s_x, ...; Fig. 4.11).
    """

    t_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    acc_enu_m_s2: np.ndarray
    q_flu_to_enu: np.ndarray
    vel_flu_m_s: np.ndarray
    euler_rad: np.ndarray
    rate_flu_rad_s: np.ndarray
    ref_pos_enu_m: np.ndarray
    ref_vel_enu_m_s: np.ndarray
    ref_yaw_rad: np.ndarray
    att_ref_rad: np.ndarray
    att_ref_rate_rad_s: np.ndarray
    att_ref_acc_rad_s2: np.ndarray
    thrust_n: np.ndarray
    torque_flu_n_m: np.ndarray
    omega_cmd_rpm: np.ndarray
    omega_rpm: np.ndarray
    saturated: np.ndarray
    internals: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class SimResult:
    """Outcome of one run.

    Attributes
    ----------
    scenario : str
        Scenario name.
    controller : str
        Controller name.
    status : "ok" | "diverged" | "invalid_command"
        How the run ended (see module docstring).
    message : str
        Human-readable detail of the status.
    sim_time_s : float
        Simulated time actually run [s].
    onset_s : float
        Step/path onset in simulation time [s].
    hold_enu_m : tuple[float, float, float]
        Position held before the onset [m] (ENU).
    log : SimLog
        The logged signals.
    metrics : FlightMetrics | None
        None if the log ends before the onset.
    loop : "own" | "px4"
        Which closed loop flew (see the module docstring).
    """

    scenario: str
    controller: str
    status: str
    message: str
    sim_time_s: float
    onset_s: float
    hold_enu_m: tuple[float, float, float]
    log: SimLog
    metrics: FlightMetrics | None
    loop: str = "own"


def simulate(
    scenario: Scenario,
    config: QuadConfig,
    controller: str | Cascade | None = None,
    *,
    log_every: int = 1,
    loop: str = "own",
) -> SimResult:
    """Fly ``scenario`` with ``controller`` (name, instance, or the scenario's default).

    Parameters
    ----------
    scenario : Scenario
        Mission, world, duration, rates (see :mod:`sitl_plant.scenario`).
    config : QuadConfig
        Airframe and gains the *controller* knows (the plant is scaled by the scenario).
    controller : str | Cascade | None
        Registered name, a ready controller, or None for ``scenario.controller``.
    log_every : int
        Log every n-th control step (1 = all).
    loop : "own" | "px4"
        The controller's own attitude loop and allocation (thesis), or the product loop:
        its position loop through SET_ATTITUDE_TARGET into the PX4 v1.14 inner loop.
        A controller given by name is then built as the daemon builds it
        (:func:`autopilot.daemon.offboard_quad_config`).
    """
    if loop not in LOOPS:
        raise ValueError(f"unknown loop {loop!r} (allowed: {', '.join(LOOPS)})")
    if loop == "px4":
        return _simulate_px4(scenario, config, controller, log_every)
    # ---------------------------------------------------------------- set-up
    ctrl = (
        make_controller(controller or scenario.controller, config)
        if not isinstance(controller, Cascade)
        else controller
    )
    ctrl.reset()
    params = build_plant_params(scenario, config)
    environment = build_environment(scenario)
    allocator = Allocator(config.airframe)
    mission_ref = MissionReference(scenario.mission)
    hold = mission_ref.pre_step_hold
    if hold is None:
        raise ValueError(f"scenario {scenario.name!r}: the mission has no step or path onset")
    lead = min(scenario.lead_s, hold.t_onset_s - hold.t_start_s)
    t_mission0 = hold.t_onset_s - lead  # mission time at simulation time 0
    t_metrics_end = _onset_item_end(mission_ref, hold.t_onset_s) - t_mission0
    dt = scenario.plant_dt_s
    ratio = max(1, round(1.0 / (scenario.control_rate_hz * dt)))
    n_steps = round(scenario.duration_s / dt)
    state = dynamics.initial_state(hold.pos_enu_m, hold.yaw_rad, hover=True, params=params)
    observer = StateObserver(scenario, params, state)
    observe, ideal = observer.observe, observer.ideal
    sample = mission_ref.sample
    update = ctrl.update
    allocate = allocator.allocate
    plant_step = dynamics.step
    disturbance_at = environment.disturbance_at
    to_vehicle_state = dynamics.to_vehicle_state
    log = _LogBuffers(n_steps // (ratio * log_every) + 1)
    rotor: RotorCommand | None = None  # set on the first step (k = 0 is a control step)
    k_end = n_steps
    status, message = "ok", f"ran {scenario.duration_s:g} s"

    # ---------------------------------------------------------------- the loop
    for k in range(n_steps):
        t = k * dt
        if k % ratio == 0:
            vs = observe(k, t, state)  # the truth (ideal sensors) or the estimate
            ref = sample(t_mission0 + t)
            out = update(t, vs, ref)
            if not (out.attitude.valid and out.torque.valid):
                status, message = "invalid_command", f"controller output invalid at t={t:.3f} s"
                k_end = k
                break
            rotor = allocate(out.torque)
            if (k // ratio) % log_every == 0:
                log.add(t, vs, ref, out, rotor, state.omega_rpm)
            if _diverged(vs if ideal else to_vehicle_state(state), ref):
                status = "diverged"
                message = f"position error > {DIVERGED_ERROR_M:g} m or tilt > 90 deg at t={t:.3f} s"
                k_end = k
                break
        state = plant_step(params, state, rotor, dt, disturbance_at(t))
    sim_time = k_end * dt
    return _result(scenario, ctrl.name, status, message, sim_time, lead, hold, t_metrics_end, log)


def _diverged(vs, ref) -> bool:
    """Non-finite or far-off true position, or a tilt past 90 deg."""
    px, py, pz = vs.pos_enu_m
    rx, ry, rz = ref.pos_enu_m
    err = abs(rx - px) + abs(ry - py) + abs(rz - pz)
    qw, qx, qy, qz = vs.q_flu_to_enu
    return not (math.isfinite(err) and err < DIVERGED_ERROR_M and qx * qx + qy * qy < 0.5)


def _result(scenario, name, status, message, sim_time, lead, hold, t_metrics_end, log, loop="own"):
    """Metrics over the step/path item and the :class:`SimResult`."""
    log = log.to_log()
    metrics = None
    if len(log.t_s) and log.t_s[-1] >= lead:
        w = log.t_s <= t_metrics_end + 1e-9  # the step/path item only, not what follows
        metrics = flight_metrics(
            log.t_s[w],
            log.pos_enu_m[w],
            log.ref_pos_enu_m[w],
            log.euler_rad[w],
            log.torque_flu_n_m[w],
            lead,
            hold.pos_enu_m,
            scenario.band_m,
        )
    return SimResult(
        scenario.name, name, status, message, sim_time, lead, hold.pos_enu_m, log, metrics, loop
    )


def _simulate_px4(
    scenario: Scenario, config: QuadConfig, controller: str | Cascade | None, log_every: int
) -> SimResult:
    """The product loop (see the module docstring)."""
    from autopilot.daemon import offboard_quad_config
    from autopilot.link import codec as C
    from autopilot.setpoint import setpoint_step
    from autopilot.thrust import make_adaptive_thrust_map
    from sitl_plant.hil.codec import rotor_command
    from sitl_plant.vehicle.attitude import Px4InnerLoopControl
    from sitl_plant.vehicle.offboard import parse_set_attitude_target

    # ---------------------------------------------------------------- set-up
    if isinstance(controller, Cascade):
        ctrl = controller
    else:
        ctrl = make_controller(controller or scenario.controller, offboard_quad_config(config))
    ctrl.reset()
    position = ctrl.position
    af = config.airframe
    params = build_plant_params(scenario, config)
    environment = build_environment(scenario)
    mixer = Allocator(af)  # only to log the torques the rotor commands produce
    # the daemon's conversion (autopilot.daemon.Daemon._mission_setpoint): its adaptive
    # thrust map calibrated by the vehicle's MPC_THR_HOVER (the virtual Pixhawk reports the
    # nominal hover throttle) and fed every sent setpoint, and its setpoint limits
    thrust = make_adaptive_thrust_map(af, af.hover_throttle, "MPC_THR_HOVER")
    limits = C.SetpointLimits(
        tilt_max_rad=math.radians(config.limits.tilt_max_deg),
        thrust_min_n=config.limits.thrust_min_frac * af.max_thrust_n,
        thrust_max_n=config.limits.thrust_max_frac * af.max_thrust_n,
    )
    order = MOTOR_ORDERS[next(k for k, g in MOTOR_ORDER_GEOMETRY.items() if g == af.geometry)]
    inner = Px4InnerLoopControl(config, order, sample_hz=scenario.inner_rate_hz)
    mission_ref = MissionReference(scenario.mission)
    hold = mission_ref.pre_step_hold
    if hold is None:
        raise ValueError(f"scenario {scenario.name!r}: the mission has no step or path onset")
    lead = min(scenario.lead_s, hold.t_onset_s - hold.t_start_s)
    t_mission0 = hold.t_onset_s - lead
    t_metrics_end = _onset_item_end(mission_ref, hold.t_onset_s) - t_mission0
    dt = scenario.plant_dt_s
    ratio_pos = max(1, round(1.0 / (scenario.offboard_rate_hz * dt)))
    ratio_inner = max(1, round(1.0 / (scenario.inner_rate_hz * dt)))
    n_steps = round(scenario.duration_s / dt)
    state = dynamics.initial_state(hold.pos_enu_m, hold.yaw_rad, hover=True, params=params)
    observer = StateObserver(scenario, params, state)
    observe, ideal = observer.observe, observer.ideal
    sample = mission_ref.sample
    plant_step = dynamics.step
    disturbance_at = environment.disturbance_at
    to_vehicle_state = dynamics.to_vehicle_state
    motor = af.motor
    log = _LogBuffers(n_steps // (ratio_pos * log_every) + 1)
    target = None
    rotor: RotorCommand | None = None
    k_end = n_steps
    status, message = "ok", f"ran {scenario.duration_s:g} s"
    cmd = None
    internals: dict[str, float] = {}

    # ---------------------------------------------------------------- the loop
    for k in range(n_steps):
        t = k * dt
        pos_step = k % ratio_pos == 0
        if pos_step:  # the daemon: state -> position loop -> SET_ATTITUDE_TARGET
            vs = observe(k, t, state)  # the truth (ideal sensors) or the estimate
            ref = sample(t_mission0 + t)
            t_ms = int(round(t * 1000.0))
            # the daemon's own step (autopilot/setpoint.py); take-off point at z = 0
            step = setpoint_step(t, position, thrust, limits, vs, ref, t_ms, vs.pos_enu_m[2])
            cmd, sp = step.command, step.setpoint
            if not cmd.valid:
                status, message = "invalid_command", f"controller output invalid at t={t:.3f} s"
                k_end = k
                break
            prev = target.thrust_norm if target is not None else 0.0
            osp, _reason = parse_set_attitude_target(  # the vehicle receives it
                t, t_ms, sp.type_mask, sp.q_frd_to_ned, sp.body_rate_frd_rad_s, sp.thrust_norm, prev
            )
            if osp is not None:
                target = osp.target
            internals = position.internals()
        if k % ratio_inner == 0 and target is not None:  # the vehicle: PX4 inner loop
            vsi = vs if pos_step else observe(k, t, state)
            motors = inner.motor_outputs(t, vsi, target)
            rotor = rotor_command(ActuatorControls(t, motors, True), order, motor)
        if pos_step:
            if (k // ratio_pos) % log_every == 0:
                u1, tau = mixer.forward(rotor.omega_rpm)
                out = ControlOutput(cmd, TorqueCommand(u1, tau), internals)
                log.add(t, vs, ref, out, rotor, state.omega_rpm)
            if _diverged(vs if ideal else to_vehicle_state(state), ref):
                status = "diverged"
                message = f"position error > {DIVERGED_ERROR_M:g} m or tilt > 90 deg at t={t:.3f} s"
                k_end = k
                break
        state = plant_step(params, state, rotor, dt, disturbance_at(t))
    sim_time = k_end * dt
    return _result(
        scenario, ctrl.name, status, message, sim_time, lead, hold, t_metrics_end, log, "px4"
    )


def warm_up(scenario: Scenario, config: QuadConfig, loop: str = "own") -> None:
    """Do the one-off work :func:`simulate` would otherwise do inside the loop's time.

    Selects (and, for numba, loads from its cache) the plant kernel and imports the
    modules of ``loop``. Callers that time :func:`simulate` call this first, so the
    real-time factor they report is the loop's; the start-up cost is reported apart.
    """
    build_plant_params(scenario, config)
    if loop == "px4":
        import autopilot.daemon  # noqa: F401
        import sitl_plant.vehicle.attitude  # noqa: F401


def _onset_item_end(mission_ref: MissionReference, t_onset_s: float) -> float:
    """Mission time [s] at which the item that starts at the onset (step/path) ends."""
    segs = mission_ref.segments
    item = next(s.item_index for s in segs if s.t0_s >= t_onset_s)
    return max(s.t1_s for s in segs if s.item_index == item)


#: Column layout of one log row (before the controller's internals): name -> width.
_COLUMNS: tuple[tuple[str, int], ...] = (
    ("t", 1),
    ("pos", 3),
    ("vel", 3),
    ("acc", 3),
    ("euler", 3),
    ("rate", 3),
    ("rpos", 3),
    ("rvel", 3),
    ("att", 3),
    ("att_rate", 3),
    ("att_acc", 3),
    ("torque", 3),
    ("q", 4),
    ("cmd", 4),
    ("omega", 4),
    ("ryaw", 1),
    ("thrust", 1),
    ("sat", 1),
)


class _LogBuffers:
    """A preallocated buffer of packed doubles, one row per logged control sample.

    Each row is written by one ``struct.pack_into`` call, so no Python float outlives the
    loop iteration that made it: the allocator keeps recycling the same (cached) memory
    (keeping every sample's floats alive in lists made the loop about a third slower).
    The rows are viewed as numpy arrays at the end.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.n = 0
        self.internal_names: tuple[str, ...] = ()
        self._pack = None
        self._row = 0
        self._buf = bytearray()

    def _start(self, internals: dict[str, float]) -> None:
        self.internal_names = tuple(internals)
        width = sum(w for _, w in _COLUMNS) + len(self.internal_names)
        st = struct.Struct("<" + "d" * width)
        self._pack = st.pack_into
        self._row = st.size
        self._buf = bytearray(st.size * self.capacity)

    def add(self, t_s, vs, ref, out, rotor, omega) -> None:
        """Append one control sample (state, reference, controller output, rotors)."""
        internals = out.internals
        if self._pack is None:
            self._start(internals)
        if self.n >= self.capacity:
            return
        names = self.internal_names
        if len(internals) == len(names):
            extra = internals.values()
        else:  # a controller changed its internals' keys: keep the rows rectangular
            extra = [internals.get(k, math.nan) for k in names]
        torque = out.torque
        att = out.attitude
        self._pack(
            self._buf,
            self.n * self._row,
            t_s,
            *vs.pos_enu_m,
            *vs.vel_enu_m_s,
            *vs.acc_enu_m_s2,
            *vs.euler_rad,
            *vs.rate_flu_rad_s,
            *ref.pos_enu_m,
            *ref.vel_enu_m_s,
            *att.euler_rad,
            *att.euler_rate_rad_s,
            *att.euler_acc_rad_s2,
            *torque.torque_flu_n_m,
            *vs.q_flu_to_enu,
            *rotor.omega_rpm,
            *omega,
            ref.yaw_rad,
            torque.thrust_n,
            1.0 if rotor.saturated else 0.0,
            *extra,
        )
        self.n += 1

    def to_log(self) -> SimLog:
        n = self.n
        width = sum(w for _, w in _COLUMNS) + len(self.internal_names)
        rows = np.frombuffer(self._buf, dtype="<f8", count=n * width).reshape(n, width)
        cols: dict[str, np.ndarray] = {}
        i = 0
        for name, w in _COLUMNS:
            cols[name] = rows[:, i].copy() if w == 1 else rows[:, i : i + w].copy()
            i += w
        internals = {k: rows[:, i + j].copy() for j, k in enumerate(self.internal_names)}
        return SimLog(
            t_s=cols["t"],
            pos_enu_m=cols["pos"],
            vel_enu_m_s=cols["vel"],
            acc_enu_m_s2=cols["acc"],
            q_flu_to_enu=cols["q"],
            vel_flu_m_s=_rotate_inverse(cols["q"], cols["vel"]),
            euler_rad=cols["euler"],
            rate_flu_rad_s=cols["rate"],
            ref_pos_enu_m=cols["rpos"],
            ref_vel_enu_m_s=cols["rvel"],
            ref_yaw_rad=cols["ryaw"],
            att_ref_rad=cols["att"],
            att_ref_rate_rad_s=cols["att_rate"],
            att_ref_acc_rad_s2=cols["att_acc"],
            thrust_n=cols["thrust"],
            torque_flu_n_m=cols["torque"],
            omega_cmd_rpm=cols["cmd"],
            omega_rpm=cols["omega"],
            saturated=cols["sat"] > 0.5,
            internals=internals,
        )


def _rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q)^T v row by row (ENU -> FLU), q (N, 4) as (w, x, y, z), v (N, 3).

    :func:`autopilot.frames.quat_rotate_inverse` applied to whole columns (it is plain
    arithmetic, so numpy arrays pass through it element-wise).
    """
    if len(q) == 0:
        return np.zeros((0, 3))
    return np.column_stack(quat_rotate_inverse(tuple(q.T), tuple(v.T)))
