"""Scenarios: a mission plus the world it is flown in (``config/scenarios/*.yaml``).

A scenario names a mission in ``config/missions/`` (or a path relative to the scenario
file) and adds what the controller does not know: disturbances, mass and inertia
scaling, the motor time constant, the sensor profile, the duration and the default
controller. Loaded strictly through :mod:`autopilot.yamlio` (errors name file, line and
key). Example::

    name: step-gust
    mission: step
    duration_s: 30.0
    controller: smc-nn
    world:
      gusts:
        - {start_s: 10.0, duration_s: 1.0, force_enu_n: [2.0, 0.0, 0.0]}

Times in ``world`` are simulation times [s]; the simulation starts ``lead_s`` before the
mission's step onset (see :mod:`sitl_plant.simulate`). The disturbance fields are those of
:mod:`sitl_plant.environment` (``wind_force_enu_n``, ``torque_flu_n_m``, ``gusts``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from autopilot.config import QuadConfig, repo_config_dir
from autopilot.control.registry import CONTROLLERS
from autopilot.mission.schema import Mission, load_mission
from autopilot.types import ZERO3, Vec3
from autopilot.yamlio import (
    ConfigError,
    ConfigIssue,
    apply_overrides,
    build_dataclass,
    load_yaml_node,
)
from sitl_plant import dynamics
from sitl_plant.environment import Environment, Gust, WindConfig

POS = {"gt": 0.0}


@dataclass(frozen=True, slots=True)
class World:
    """What the plant really is and what acts on it (unknown to the controller).

    Attributes
    ----------
    mass_scale, inertia_scale : float
        True mass / inertia = nominal x scale.
    motor_time_constant_s : float | None
        Rotor lag T_m [s]; None = the airframe's.
    ground : bool
        Ground plane at z = 0.
    sensors : "ideal" | "default" | "gazebo"
        "ideal" feeds the true state to the controller; any other
        :data:`sitl_plant.sensors.PROFILES` profile samples the plant's sensors at
        ``sensor_rate_hz`` (GPS at 10 Hz, no delay: ``sitl-plant run``'s defaults) and
        feeds the virtual Pixhawk's estimator (:mod:`sitl_plant.vehicle.estimator`),
        whose estimate the controller (and, with ``--loop px4``, the inner loop) sees.
    seed : int
        Noise seed of the sensors.
    sensor_rate_hz : float
        IMU/baro/mag sample rate [Hz] (HIL_SENSOR's 250 Hz).
    wind_force_enu_n : Vec3
        Constant external force [N], ENU, from t = 0 (the "wind" of step-wind).
    torque_flu_n_m : Vec3
        Constant external torque [N m], body FLU, from t = 0.
    gusts : tuple[Gust, ...]
        Force/torque pulses added on top (:class:`sitl_plant.environment.Gust`:
        ``start_s``, ``duration_s``, ``force_enu_n``, ``torque_flu_n_m``, ``shape``).
    """

    mass_scale: float = field(default=1.0, metadata=POS)
    inertia_scale: float = field(default=1.0, metadata=POS)
    motor_time_constant_s: float | None = field(default=None, metadata=POS)
    ground: bool = True
    sensors: Literal["ideal", "default", "gazebo"] = "ideal"
    seed: int = 0
    sensor_rate_hz: float = field(default=250.0, metadata={"gt": 0.0, "le": 1000.0})
    wind_force_enu_n: Vec3 = ZERO3
    torque_flu_n_m: Vec3 = ZERO3
    gusts: tuple[Gust, ...] = ()

    def wind(self) -> WindConfig:
        """The disturbance part as :class:`sitl_plant.environment.WindConfig`."""
        return WindConfig(self.wind_force_enu_n, self.gusts, self.torque_flu_n_m)


@dataclass(frozen=True, slots=True)
class ScenarioFile:
    """The YAML layout of a scenario file (``mission`` is a name or a path)."""

    name: str
    mission: str
    duration_s: float = field(metadata=POS)
    controller: str = field(default="smc-nn", metadata={"choices": tuple(CONTROLLERS)})
    description: str = ""
    lead_s: float = field(default=1.0, metadata={"ge": 0.0})
    control_rate_hz: float = field(default=1000.0, metadata={"gt": 0.0, "le": 1000.0})
    plant_dt_s: float = field(default=0.001, metadata={"gt": 0.0, "le": 0.01})
    band_m: float = field(default=0.02, metadata=POS)
    world: World = World()
    offboard_rate_hz: float = field(default=100.0, metadata={"gt": 0.0, "le": 1000.0})
    inner_rate_hz: float = field(default=250.0, metadata={"gt": 0.0, "le": 1000.0})


@dataclass(frozen=True, slots=True)
class Scenario:
    """A loaded scenario: the file's fields plus the validated mission.

    Attributes
    ----------
    name, description, controller : str
        As in the file.
    mission : Mission
        The validated mission.
    mission_path : Path
        Where it was read from.
    duration_s, lead_s : float
        Simulated time [s]; time simulated before the step onset [s].
    control_rate_hz, plant_dt_s : float
        Controller rate [Hz]; plant integration step [s].
    band_m : float
        Tolerance band of the reaching time [m].
    world : World
        Disturbances and plant scaling.
    source : str
        The scenario file.
    offboard_rate_hz : float
        ``--loop px4`` only: rate [Hz] of the position loop and its SET_ATTITUDE_TARGET
        stream (default 100 Hz, the daemon's ``rate_hz``).
    inner_rate_hz : float
        ``--loop px4`` only: rate [Hz] of the PX4 inner loop (default 250 Hz, one cycle
        per HIL_SENSOR as PX4 SITL runs on our HIL link).
    """

    name: str
    description: str
    controller: str
    mission: Mission
    mission_path: Path
    duration_s: float
    lead_s: float
    control_rate_hz: float
    plant_dt_s: float
    band_m: float
    world: World
    source: str
    offboard_rate_hz: float = 100.0
    inner_rate_hz: float = 250.0


def scenario_dir() -> Path:
    """The packaged ``scenarios/`` (``config/scenarios`` of the repository; honours
    ``$AUTOPILOT_CONFIG_DIR``; see :func:`autopilot.config.repo_config_dir`)."""
    return repo_config_dir() / "scenarios"


def scenario_names() -> list[str]:
    """Names of the shipped scenarios (file stems), sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def resolve_scenario_path(name_or_path: str) -> Path:
    """A scenario name (``step``) or a path -> the file path; FileNotFoundError if neither."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    cand = scenario_dir() / f"{name_or_path}.yaml"
    if cand.exists():
        return cand
    if p.exists():
        return p
    known = ", ".join(scenario_names())
    raise FileNotFoundError(f"no scenario {name_or_path!r} (not a file; known names: {known})")


def _resolve_mission_path(mission: str, scenario_path: Path) -> Path:
    p = Path(mission)
    if p.suffix in (".yaml", ".yml"):
        return p if p.is_absolute() else (scenario_path.parent / p)
    return repo_config_dir() / "missions" / f"{mission}.yaml"  # a packaged mission by name


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load and validate a scenario (and its mission).

    ``overrides`` are ``key.path=value`` strings applied to the scenario file (e.g.
    ``world.mass_scale=1.2``). Raises :class:`autopilot.yamlio.ConfigError` naming file,
    line and key, or FileNotFoundError for an unknown name.
    """
    path = resolve_scenario_path(name_or_path)
    node = load_yaml_node(path)
    if overrides:
        node = apply_overrides(node, overrides, str(path))
    f: ScenarioFile = build_dataclass(ScenarioFile, node, str(path))
    mpath = _resolve_mission_path(f.mission, path)
    if not mpath.exists():
        vnode = next((v for k, v in node.value if k.value == "mission"), node)  # type: ignore[union-attr]
        mark = vnode.start_mark
        raise ConfigError(
            [
                ConfigIssue(
                    str(path),
                    mark.line + 1,
                    mark.column + 1,
                    "mission",
                    f"no mission {f.mission!r} (looked for {mpath})",
                )
            ]
        )
    mission = load_mission(mpath)
    return Scenario(
        name=f.name,
        description=f.description,
        controller=f.controller,
        mission=mission,
        mission_path=mpath,
        duration_s=f.duration_s,
        lead_s=f.lead_s,
        control_rate_hz=f.control_rate_hz,
        plant_dt_s=f.plant_dt_s,
        band_m=f.band_m,
        world=f.world,
        source=str(path),
        offboard_rate_hz=f.offboard_rate_hz,
        inner_rate_hz=f.inner_rate_hz,
    )


def with_world(scenario: Scenario, **changes) -> Scenario:
    """A copy of ``scenario`` with some :class:`World` fields replaced."""
    return dataclasses.replace(scenario, world=dataclasses.replace(scenario.world, **changes))


def build_plant_params(scenario: Scenario, config: QuadConfig) -> dynamics.PlantParams:
    """The true plant of ``scenario`` around the nominal airframe of ``config``."""
    w = scenario.world
    return dynamics.PlantParams(
        config.airframe,
        mass_scale=w.mass_scale,
        inertia_scale=w.inertia_scale,
        motor_time_constant_s=w.motor_time_constant_s,
        ground_enabled=w.ground,
    )


def build_environment(scenario: Scenario) -> Environment:
    """The disturbance source of ``scenario`` (engineer A's :class:`Environment`)."""
    return Environment(scenario.world.wind())
