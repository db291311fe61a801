"""Typed, frozen hand-off records shared by every pure core.

Frames and units are part of every field name:

* ``enu`` -- the thesis's inertial frame (x east, y north, z up; eq. 2.9 rotation).
* ``flu`` -- the thesis's body frame ("+" geometry: x along the arm of rotor 1,
  y along the arm of rotor 2, z up).
* ``ned`` / ``frd`` -- MAVLink's frames. They appear only at the link boundary, and
  every conversion between the two families lives in :mod:`autopilot.frames`.

Vectors are plain ``tuple[float, float, float]`` (not numpy arrays): the hot loop runs
1000 times per simulated second and tuple arithmetic on 3-vectors is several times
cheaper than numpy there. Quaternions are ``(w, x, y, z)``.

A non-finite value must never cross one of these hand-offs; producers set
``valid=False`` instead and runners decide what to do (hold, land, refuse).
"""

from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Vec4 = tuple[float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)
QUAT_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Rigid-body state as the controllers see it, in thesis frames.

    Attributes
    ----------
    t_s : float
        Time of validity [s], in the clock of whoever produced the state.
    pos_enu_m : Vec3
        Position of the centre of gravity [m], inertial ENU (z up).
    vel_enu_m_s : Vec3
        Velocity [m/s], inertial ENU.
    q_flu_to_enu : Quat
        Attitude quaternion (w, x, y, z) rotating body-FLU vectors into ENU; its rotation
        matrix is R of eq. 2.9.
    rate_flu_rad_s : Vec3
        Body angular rates (p, q, r) [rad/s], body FLU (eq. 2.5).
    euler_rad : Vec3
        (phi, theta, psi) [rad], ZYX Euler angles of eq. 2.9. Redundant with the
        quaternion; carried so that the controllers need not recompute it.
    acc_enu_m_s2 : Vec3
        Linear acceleration [m/s^2], ENU, where known (zero otherwise).
    """

    t_s: float
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    q_flu_to_enu: Quat
    rate_flu_rad_s: Vec3
    euler_rad: Vec3
    acc_enu_m_s2: Vec3 = ZERO3


@dataclass(frozen=True, slots=True)
class Reference:
    """Time-parameterised position/yaw reference, thesis frame (ENU).

    Attributes
    ----------
    t_s : float
        Time [s] the sample belongs to.
    pos_enu_m, vel_enu_m_s, acc_enu_m_s2 : Vec3
        Desired position [m], velocity [m/s] and acceleration [m/s^2], ENU.
    yaw_rad, yaw_rate_rad_s, yaw_acc_rad_s2 : float
        Desired heading psi_d [rad] (ENU convention: 0 = body x along east,
        counter-clockwise positive seen from above) and its derivatives.
    """

    t_s: float
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3 = ZERO3
    acc_enu_m_s2: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """Output of a position loop: collective thrust plus attitude reference.

    Attributes
    ----------
    thrust_n : float
        Collective thrust U1 [N] along body +z (eq. 3.16).
    euler_rad : Vec3
        Desired (phi_d, theta_d, psi_d) [rad] (eq. 3.19), thesis frames.
    euler_rate_rad_s : Vec3
        Their time derivatives [rad/s] (feed-forward; zero if unknown).
    euler_acc_rad_s2 : Vec3
        Their second derivatives [rad/s^2] (feed-forward; zero if unknown).
    valid : bool
        False if the producer could not compute a finite command.
    """

    thrust_n: float
    euler_rad: Vec3
    euler_rate_rad_s: Vec3 = ZERO3
    euler_acc_rad_s2: Vec3 = ZERO3
    valid: bool = True


@dataclass(frozen=True, slots=True)
class TorqueCommand:
    """Output of an attitude loop: collective thrust and body torques.

    Attributes
    ----------
    thrust_n : float
        U1 [N], body +z.
    torque_flu_n_m : Vec3
        (U2, U3, U4) = (tau_phi, tau_theta, tau_psi) [N m], body FLU (eq. 2.21-2.23).
    valid : bool
        False if the producer could not compute a finite command.
    """

    thrust_n: float
    torque_flu_n_m: Vec3
    valid: bool = True


@dataclass(frozen=True, slots=True)
class RotorCommand:
    """Commanded rotor speeds, thesis rotor order 1..4 ("+" geometry).

    Attributes
    ----------
    omega_rpm : Vec4
        Commanded steady-state rotor speeds [rpm]; always within the airframe's
        limits (or all zero when the motors are stopped).
    saturated : bool
        True if allocation had to give up part of the demand.
    """

    omega_rpm: Vec4
    saturated: bool = False


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What one full cascade update produced, for logging and plots.

    Attributes
    ----------
    attitude : AttitudeCommand
        Position-loop output.
    torque : TorqueCommand
        Attitude-loop output.
    internals : dict[str, float]
        Named scalars for logs (alpha_x, s_x, ...); never used for control.
    """

    attitude: AttitudeCommand
    torque: TorqueCommand
    internals: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU reading, body FRD (MAVLink convention).

    Attributes
    ----------
    t_s : float
        Sample time [s].
    accel_frd_m_s2 : Vec3
        Specific force [m/s^2]; at rest level it reads about (0, 0, -9.81).
    gyro_frd_rad_s : Vec3
        Angular rate [rad/s].
    """

    t_s: float
    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3


@dataclass(frozen=True, slots=True)
class SensorSample:
    """Everything one HIL_SENSOR frame carries, FRD body frame, SI-ish units.

    Attributes
    ----------
    t_s : float
        Sample time [s].
    accel_frd_m_s2, gyro_frd_rad_s : Vec3
        IMU [m/s^2 specific force], [rad/s].
    mag_frd_gauss : Vec3
        Magnetic field [gauss].
    abs_pressure_hpa : float
        Static pressure [hPa].
    pressure_alt_m : float
        Barometric altitude [m] (ISA).
    temperature_c : float
        [deg C].
    fields_updated : int
        HIL_SENSOR ``fields_updated`` bit mask.
    """

    t_s: float
    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3
    mag_frd_gauss: Vec3
    abs_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float
    fields_updated: int = 0x1BFF


@dataclass(frozen=True, slots=True)
class GpsSample:
    """One GPS fix (as HIL_GPS carries it, converted to SI).

    Attributes
    ----------
    t_s : float
        Time of validity [s].
    lat_deg, lon_deg : float
        WGS-84 [deg].
    alt_msl_m : float
        [m] above mean sea level.
    vel_ned_m_s : Vec3
        Velocity [m/s], NED.
    eph_m, epv_m : float
        Horizontal / vertical accuracy [m].
    fix_type : int
        3 = 3-D fix.
    satellites : int
        Satellites visible.
    """

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_m_s: Vec3
    eph_m: float = 0.3
    epv_m: float = 0.4
    fix_type: int = 3
    satellites: int = 10


@dataclass(frozen=True, slots=True)
class ActuatorControls:
    """HIL_ACTUATOR_CONTROLS contents in our terms.

    Attributes
    ----------
    t_s : float
        Time [s] of the sensor frame this answers.
    controls : tuple[float, ...]
        16 normalised outputs; motors 0..1 in the configured motor order.
    armed : bool
        Mode bit 128.
    lockstep : bool
        Flags bit 0.
    """

    t_s: float
    controls: tuple[float, ...]
    armed: bool
    lockstep: bool = True
