"""Airframe, motor, limits and controller configuration as validated frozen dataclasses.

``load_quad_config(path)`` reads ``config/quad_thesis.yaml`` (or another airframe
file) through :mod:`autopilot.yamlio`, so every error names file, line and key.
There are no module-level configuration globals: callers pass the loaded object on.

Units follow the thesis and Quad-Sim (see ``docs/thesis-deviations.md``): rotor speeds
are in rpm, so C_T is N/rpm^2 and C_H is N m/rpm^2 (Table 4.1 prints "rad^-2").
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from autopilot.yamlio import (
    ConfigError,
    ConfigIssue,
    apply_overrides,
    build_dataclass,
    load_yaml_node,
)

POS = {"gt": 0.0}
NONNEG = {"ge": 0.0}


#: kinds of packaged YAML -> their sub-directory of the packaged config
CONFIG_KINDS = {"airframe": "", "mission": "missions", "scenario": "scenarios"}


def repo_config_dir() -> Path:
    """Directory holding the shipped YAML: airframes, ``missions/``, ``scenarios/``.

    ``$AUTOPILOT_CONFIG_DIR`` overrides; else the installed package ``autopilot.data``
    (the repository's ``config/`` mapped into the wheel, see setup.py) through
    :mod:`importlib.resources`; else, in a source tree that was never installed, the
    ``config/`` beside the ``autopilot`` package.
    """
    env = os.environ.get("AUTOPILOT_CONFIG_DIR")
    if env:
        return Path(env)
    try:
        root = resources.files("autopilot.data")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "config"
    if not isinstance(root, Path):  # e.g. a zipped install: not supported
        raise RuntimeError(f"autopilot.data is not a directory on disk ({root!r})")
    return root


def packaged_names(kind: str) -> list[str]:
    """Names (file stems) of the packaged files of ``kind`` ("airframe", "mission",
    "scenario"), sorted."""
    d = repo_config_dir() / CONFIG_KINDS[kind]
    return sorted(p.stem for p in d.glob("*.yaml"))


def _is_bare_name(text: str) -> bool:
    return bool(text) and "/" not in text and os.sep not in text and not text.startswith(".")


def packaged_path(kind: str, name: str) -> Path:
    """The packaged file of ``kind`` called ``name`` (``step`` or ``step.yaml``).

    Raises :class:`autopilot.yamlio.ConfigError` (unreadable) naming the packaged names.
    """
    stem = name[: -len(Path(name).suffix)] if Path(name).suffix in (".yaml", ".yml") else name
    cand = repo_config_dir() / CONFIG_KINDS[kind] / f"{stem}.yaml"
    if _is_bare_name(name) and cand.is_file():
        return cand
    known = ", ".join(packaged_names(kind)) or "none"
    raise ConfigError(
        [ConfigIssue(name, 1, 1, "", f"cannot read file: no such file, and no packaged {kind} "
                     f"of that name (packaged {kind}s: {known})")],
        unreadable=True,
    )  # fmt: skip


def resolve_config_path(name_or_path: str | Path, kind: str) -> Path:
    """A path that exists is a path; otherwise a bare name (``step``, ``quad_thesis.yaml``)
    is looked up among the packaged files of ``kind`` (see :func:`packaged_path`).

    Raises :class:`autopilot.yamlio.ConfigError` (unreadable) when it is neither.
    """
    p = Path(name_or_path)
    if p.exists():  # a file, or something the loader reports as unreadable
        return p
    if _is_bare_name(str(name_or_path)):
        return packaged_path(kind, str(name_or_path))
    known = ", ".join(packaged_names(kind)) or "none"
    raise ConfigError(
        [
            ConfigIssue(
                str(p),
                1,
                1,
                "",
                f"cannot read file: no such file (packaged {kind}s, by name: {known})",
            )
        ],
        unreadable=True,
    )


@dataclass(frozen=True, slots=True)
class MotorModel:
    """Quad-Sim motor model: Omega_ss = c_r * throttle_pct + omega_b, first-order lag.

    Attributes
    ----------
    c_r_rpm_per_pct : float
        Slope C_R [rpm per % throttle].
    omega_b_rpm : float
        Offset omega_b [rpm] at 0 % throttle (the armed idle speed).
    time_constant_s : float
        First-order lag T_m [s].
    """

    c_r_rpm_per_pct: float = field(default=80.584, metadata=POS)
    omega_b_rpm: float = field(default=976.2, metadata=NONNEG)
    time_constant_s: float = field(default=0.076, metadata=POS)

    @property
    def omega_min_rpm(self) -> float:
        """Lowest armed rotor speed [rpm] (0 % throttle)."""
        return self.omega_b_rpm

    @property
    def omega_max_rpm(self) -> float:
        """Highest rotor speed [rpm] (100 % throttle)."""
        return self.c_r_rpm_per_pct * 100.0 + self.omega_b_rpm

    def omega_from_throttle(self, throttle_01: float) -> float:
        """Steady-state rotor speed [rpm] for a normalised throttle in [0, 1]."""
        u = 0.0 if not math.isfinite(throttle_01) else min(1.0, max(0.0, throttle_01))
        return self.c_r_rpm_per_pct * 100.0 * u + self.omega_b_rpm

    def throttle_from_omega(self, omega_rpm: float) -> float:
        """Normalised throttle in [0, 1] whose steady-state speed is ``omega_rpm``."""
        u = (omega_rpm - self.omega_b_rpm) / (self.c_r_rpm_per_pct * 100.0)
        return min(1.0, max(0.0, u))


@dataclass(frozen=True, slots=True)
class Airframe:
    """Rigid-body and rotor parameters (Table 4.1).

    Attributes
    ----------
    mass_kg : float
        m [kg].
    inertia_kg_m2 : tuple[float, float, float]
        (I_xx, I_yy, I_zz) [kg m^2], body FLU (eq. 2.15).
    rotor_inertia_kg_m2 : float
        J_m [kg m^2] of one rotor (eq. 2.25).
    c_t_n_per_rpm2 : float
        Thrust coefficient C_T [N/rpm^2] (eq. 2.18).
    c_h_nm_per_rpm2 : float
        Hub-torque coefficient C_H [N m/rpm^2] (eq. 2.19).
    arm_length_m : float
        l [m], centre to rotor axis.
    gravity_m_s2 : float
        g [m/s^2].
    drag_force_n_s_m : tuple[float, float, float]
        (C_dx, C_dy, C_dz) [N s/m], eq. 2.26 (default 0: not given by the thesis).
    drag_torque_n_m_s : tuple[float, float, float]
        (C_ax, C_ay, C_az) [N m s/rad], eq. 2.26.
    geometry : "plus" | "x"
        Rotor layout. "plus" is the thesis's (eq. 2.24); "x" is PX4's quad-X.
    motor : MotorModel
        Motor speed model and limits.
    """

    mass_kg: float = field(metadata=POS)
    inertia_kg_m2: tuple[float, float, float]
    rotor_inertia_kg_m2: float = field(metadata=NONNEG)
    c_t_n_per_rpm2: float = field(metadata=POS)
    c_h_nm_per_rpm2: float = field(metadata=POS)
    arm_length_m: float = field(metadata=POS)
    gravity_m_s2: float = field(default=9.81, metadata=POS)
    drag_force_n_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_torque_n_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    geometry: Literal["plus", "x"] = "plus"
    motor: MotorModel = MotorModel()

    def __post_init__(self) -> None:
        if any(not (i > 0.0) for i in self.inertia_kg_m2):
            raise ValueError(f"inertia_kg_m2 must be positive, got {self.inertia_kg_m2}")
        if any(c < 0.0 for c in self.drag_force_n_s_m + self.drag_torque_n_m_s):
            raise ValueError("drag coefficients must be >= 0")
        if self.max_thrust_n <= self.mass_kg * self.gravity_m_s2:
            raise ValueError(
                f"max thrust {self.max_thrust_n:.2f} N cannot lift "
                f"{self.mass_kg * self.gravity_m_s2:.2f} N"
            )

    @property
    def weight_n(self) -> float:
        """m g [N]."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust [N] at full throttle on every rotor."""
        return 4.0 * self.c_t_n_per_rpm2 * self.motor.omega_max_rpm**2

    @property
    def hover_omega_rpm(self) -> float:
        """Rotor speed [rpm] at which four rotors carry the weight (eq. 2.20)."""
        return math.sqrt(self.weight_n / (4.0 * self.c_t_n_per_rpm2))

    @property
    def hover_throttle(self) -> float:
        """Normalised throttle [0..1] of hover (the MPC_THR_HOVER equivalent)."""
        return self.motor.throttle_from_omega(self.hover_omega_rpm)


@dataclass(frozen=True, slots=True)
class Limits:
    """Command limits shared by the controllers and the link.

    Attributes
    ----------
    tilt_max_deg : float
        |phi_d|, |theta_d| limit [deg] (thesis section 5.2: 12 deg).
    thrust_min_frac, thrust_max_frac : float
        Collective thrust limits as fractions of the maximum thrust.
    """

    tilt_max_deg: float = field(default=12.0, metadata={"gt": 0.0, "lt": 80.0})
    thrust_min_frac: float = field(default=0.0, metadata={"ge": 0.0, "lt": 1.0})
    thrust_max_frac: float = field(default=1.0, metadata={"gt": 0.0, "le": 1.0})


@dataclass(frozen=True, slots=True)
class AxisGains:
    """Sliding-surface slope alpha and reaching gain beta of one axis (Table 4.2)."""

    alpha: float = field(metadata=POS)
    beta: float = field(metadata=POS)


@dataclass(frozen=True, slots=True)
class SmcGains:
    """Table 4.2: one (alpha, beta) pair per position and attitude axis."""

    x: AxisGains
    y: AxisGains
    z: AxisGains
    phi: AxisGains
    theta: AxisGains
    psi: AxisGains


@dataclass(frozen=True, slots=True)
class NnConfig:
    """Online alpha adaptation (eq. 3.20-3.25); values chosen by us, see docs.

    Attributes
    ----------
    gamma : tuple[float, float, float]
        Learning rate per position axis (x, y, z) [1/(m^2 s)] (per-second form).
    activation : "tanh" | "sigmoid"
        f(H) of eq. 3.21 or eq. 3.22.
    a : float
        Shape parameter of the activation.
    alpha_min, alpha_max : tuple[float, float, float]
        Bounds on the adapted alpha per axis.
    update : "corrected" | "printed"
        Sign/derivative of the update: the errata's gradient, or eq. 3.25 as printed.
    """

    gamma: tuple[float, float, float]
    activation: Literal["tanh", "sigmoid"] = "tanh"
    a: float = field(default=1.0, metadata=POS)
    alpha_min: tuple[float, float, float] = (0.05, 0.05, 0.5)
    alpha_max: tuple[float, float, float] = (3.0, 3.0, 5.0)
    update: Literal["corrected", "printed"] = "corrected"


@dataclass(frozen=True, slots=True)
class AttitudeReferenceConfig:
    """How phi_d, theta_d get their derivatives for the attitude law (eq. 3.10-3.11).

    Attributes
    ----------
    method : "filtered" | "second_order"
        "filtered": the thesis's Simulink filtered derivative N s/(s + N).
        "second_order": a critically damped 2nd-order reference filter giving angle,
        rate and acceleration together.
    filter_n_rad_s : float
        N of the filtered derivative [rad/s].
    omega_n_rad_s : float
        Natural frequency of the second-order filter [rad/s].
    """

    method: Literal["filtered", "second_order"] = "second_order"
    filter_n_rad_s: float = field(default=100.0, metadata=POS)
    omega_n_rad_s: float = field(default=12.0, metadata=POS)


@dataclass(frozen=True, slots=True)
class PidGains:
    """Cascaded PID baseline gains (position -> attitude), tuned by us (see docs).

    Position loop per axis (x, y, z): kp [1/s^2], ki [1/s^3], kd [1/s], integrator
    clamp pos_i_limit [m s], integration only while |e'| < pos_i_speed_gate [m/s];
    attitude loop per axis (phi, theta, psi): kp [1/s^2],
    ki [1/s^3], kd [1/s], integrator clamp att_i_limit [rad s].
    """

    pos_kp: tuple[float, float, float] = (1.5, 1.5, 4.0)
    pos_ki: tuple[float, float, float] = (0.3, 0.3, 1.0)
    pos_kd: tuple[float, float, float] = (2.4, 2.4, 4.0)
    att_kp: tuple[float, float, float] = (150.0, 150.0, 40.0)
    att_ki: tuple[float, float, float] = (0.0, 0.0, 0.0)
    att_kd: tuple[float, float, float] = (20.0, 20.0, 10.0)
    pos_i_limit: tuple[float, float, float] = (5.0, 5.0, 5.0)
    pos_i_speed_gate: tuple[float, float, float] = (0.05, 0.05, 0.05)
    att_i_limit: tuple[float, float, float] = (0.2, 0.2, 0.2)

    def __post_init__(self) -> None:
        for name in ("pos_kp", "pos_ki", "pos_kd", "att_kp", "att_ki", "att_kd"):
            if any(not (k >= 0.0) for k in getattr(self, name)):
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if any(not (v > 0.0) for v in self.pos_i_limit + self.att_i_limit):
            raise ValueError("pos_i_limit and att_i_limit must be > 0")
        if any(not (v >= 0.0) for v in self.pos_i_speed_gate):
            raise ValueError("pos_i_speed_gate must be >= 0")


@dataclass(frozen=True, slots=True)
class QuadConfig:
    """Everything ``config/quad_thesis.yaml`` holds."""

    name: str
    airframe: Airframe
    limits: Limits
    smc: SmcGains
    nn: NnConfig
    attitude_reference: AttitudeReferenceConfig = AttitudeReferenceConfig()
    pid: PidGains = PidGains()
    # Sections owned by later controllers are kept as free mappings of numbers and
    # validated by the controller that reads them (see autopilot/control/registry.py).
    extra_gains: dict[str, dict[str, float]] = field(default_factory=dict)


def load_quad_config(
    path: str | Path | None = None, overrides: list[str] | None = None
) -> QuadConfig:
    """Load and validate an airframe/gains file (default: the packaged ``quad_thesis``).

    ``path`` is a file path, or the name of a packaged airframe (``quad_thesis``).
    ``overrides`` are ``key.path=value`` strings applied before validation.
    Raises :class:`autopilot.yamlio.ConfigError` naming file, line and key.
    """
    p = resolve_config_path(path if path is not None else "quad_thesis", "airframe")
    node = load_yaml_node(p)
    if overrides:
        node = apply_overrides(node, overrides, str(p))
    return build_dataclass(QuadConfig, node, str(p))
