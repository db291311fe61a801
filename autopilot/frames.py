"""The one frames module: every rotation, frame change and geodetic conversion.

Thesis frames (used inside the control core and the plant)
    * inertial ``enu``: x east, y north, z up (the thesis's z "points away from Earth").
    * body ``flu``: "+" geometry, x along the arm of rotor 1, y along rotor 2, z up.
    * attitude: R = Rz(psi) Ry(theta) Rx(phi), eq. 2.9, mapping body -> inertial.

MAVLink frames (used on every MAVLink boundary)
    * inertial ``ned``: x north, y east, z down.
    * body ``frd``: x forward (rotor 1 arm), y right, z down.
    * quaternions are (w, x, y, z) and rotate body FRD vectors into NED.

Relations (checked by ``tests/test_frames.py``):
    v_ned = (v_enu.y, v_enu.x, -v_enu.z);  v_frd = (v_flu.x, -v_flu.y, -v_flu.z)
    roll_ned = phi,  pitch_ned = -theta,  yaw_ned = pi/2 - psi  (all wrapped).

No other module may flip a sign to change frames.
"""

from __future__ import annotations

import math

from autopilot.types import Quat, Vec3

Mat3 = tuple[Vec3, Vec3, Vec3]

_INV_SQRT2 = 1.0 / math.sqrt(2.0)
#: Quaternion of the fixed rotation that maps ENU vectors to NED (180 deg about (1,1,0)).
Q_ENU_TO_NED: Quat = (0.0, _INV_SQRT2, _INV_SQRT2, 0.0)
#: Quaternion of the fixed rotation that maps FRD vectors to FLU (180 deg about x).
Q_FRD_TO_FLU: Quat = (0.0, 1.0, 0.0, 0.0)

#: Mean Earth radius [m] used for the local tangent-plane projection (as PX4 uses).
EARTH_RADIUS_M = 6_371_000.0


# --------------------------------------------------------------------------- angles
def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle [rad] into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------- vectors
def enu_to_ned(v_enu: Vec3) -> Vec3:
    """Inertial vector ENU -> NED (any unit)."""
    return (v_enu[1], v_enu[0], -v_enu[2])


def ned_to_enu(v_ned: Vec3) -> Vec3:
    """Inertial vector NED -> ENU (any unit)."""
    return (v_ned[1], v_ned[0], -v_ned[2])


def flu_to_frd(v_flu: Vec3) -> Vec3:
    """Body vector FLU -> FRD (any unit)."""
    return (v_flu[0], -v_flu[1], -v_flu[2])


def frd_to_flu(v_frd: Vec3) -> Vec3:
    """Body vector FRD -> FLU (any unit)."""
    return (v_frd[0], -v_frd[1], -v_frd[2])


# --------------------------------------------------------------------------- quaternions
def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b, both (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: Quat) -> Quat:
    """Conjugate (= inverse for a unit quaternion)."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    """Unit quaternion with w >= 0. Raises ValueError on a zero or non-finite input."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 1e-12 and math.isfinite(n)):
        raise ValueError(f"cannot normalise quaternion {q!r}")
    s = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate vector v by unit quaternion q (v' = q v q*)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 * cross(q_vec, v)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def quat_rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """Rotate vector v by the inverse of unit quaternion q."""
    return quat_rotate(quat_conj(q), v)


def quat_to_rotation(q: Quat) -> Mat3:
    """Rotation matrix (rows) of a unit quaternion."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def rotation_to_quat(r: Mat3) -> Quat:
    """Unit quaternion (w >= 0) of a proper rotation matrix (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return quat_normalize(q)


def euler_zyx_to_rotation(phi: float, theta: float, psi: float) -> Mat3:
    """R = Rz(psi) Ry(theta) Rx(phi), eq. 2.9 (body -> inertial)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (  # eq. 2.9
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


def quat_from_euler_zyx(phi: float, theta: float, psi: float) -> Quat:
    """Quaternion (w,x,y,z) of Rz(psi) Ry(theta) Rx(phi) (eq. 2.9)."""
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q = (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def euler_zyx_from_quat(q: Quat) -> Vec3:
    """(phi, theta, psi) [rad] of a unit quaternion, ZYX convention (eq. 2.9).

    theta is clamped to [-pi/2, pi/2]; at the singularity psi absorbs the roll.
    """
    w, x, y, z = q
    sin_theta = 2.0 * (w * y - z * x)
    sin_theta = 1.0 if sin_theta > 1.0 else (-1.0 if sin_theta < -1.0 else sin_theta)
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(sin_theta)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (phi, theta, psi)


def euler_rates_from_body_rates(euler_rad: Vec3, rate_flu_rad_s: Vec3) -> Vec3:
    """(phi_dot, theta_dot, psi_dot) from body rates (p, q, r), eq. 2.10/2.12.

    Singular at theta = +-pi/2; callers keep |theta| well below that (tilt limit).
    """
    phi, theta, _ = euler_rad
    p, q, r = rate_flu_rad_s
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    tt = math.tan(theta)
    return (  # eq. 2.12, last three rows
        p + q * sf * tt + r * cf * tt,
        q * cf - r * sf,
        (q * sf + r * cf) / ct,
    )


def body_rates_from_euler_rates(euler_rad: Vec3, euler_rate_rad_s: Vec3) -> Vec3:
    """Inverse of :func:`euler_rates_from_body_rates` (T^-1 of eq. 2.10)."""
    phi, theta, _ = euler_rad
    dphi, dtheta, dpsi = euler_rate_rad_s
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return (
        dphi - st * dpsi,
        cf * dtheta + sf * ct * dpsi,
        -sf * dtheta + cf * ct * dpsi,
    )


# --------------------------------------------------------------------------- attitude frames
def q_flu_enu_to_frd_ned(q_flu_to_enu: Quat) -> Quat:
    """Thesis attitude (FLU->ENU) -> MAVLink attitude (FRD->NED), both (w,x,y,z)."""
    return quat_normalize(quat_mul(quat_mul(Q_ENU_TO_NED, q_flu_to_enu), Q_FRD_TO_FLU))


def q_frd_ned_to_flu_enu(q_frd_to_ned: Quat) -> Quat:
    """MAVLink attitude (FRD->NED) -> thesis attitude (FLU->ENU), both (w,x,y,z)."""
    # Both fixed rotations are 180-degree turns, so each is its own inverse.
    return quat_normalize(quat_mul(quat_mul(Q_ENU_TO_NED, q_frd_to_ned), Q_FRD_TO_FLU))


def euler_enu_to_ned(euler_enu_rad: Vec3) -> Vec3:
    """Thesis (phi, theta, psi) -> MAVLink (roll, pitch, yaw) [rad], yaw wrapped."""
    phi, theta, psi = euler_enu_rad
    return (phi, -theta, wrap_pi(0.5 * math.pi - psi))


def euler_ned_to_enu(euler_ned_rad: Vec3) -> Vec3:
    """MAVLink (roll, pitch, yaw) -> thesis (phi, theta, psi) [rad], psi wrapped."""
    roll, pitch, yaw = euler_ned_rad
    return (roll, -pitch, wrap_pi(0.5 * math.pi - yaw))


def yaw_enu_to_ned(psi_enu_rad: float) -> float:
    """Heading: thesis psi (0 = east, CCW) -> NED yaw (0 = north, CW) [rad]."""
    return wrap_pi(0.5 * math.pi - psi_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading: NED yaw (0 = north, CW) -> thesis psi (0 = east, CCW) [rad]."""
    return wrap_pi(0.5 * math.pi - yaw_ned_rad)


# --------------------------------------------------------------------------- geodetic
def ned_to_geodetic(
    pos_ned_m: Vec3, home_lat_deg: float, home_lon_deg: float, home_alt_m: float
) -> tuple[float, float, float]:
    """Local NED position around home -> (lat_deg, lon_deg, alt_m).

    Azimuthal equidistant projection on a sphere of radius :data:`EARTH_RADIUS_M`
    (the projection PX4's ``MapProjection`` uses); altitude is home altitude minus down.
    """
    lat0 = math.radians(home_lat_deg)
    lon0 = math.radians(home_lon_deg)
    x_rad = pos_ned_m[0] / EARTH_RADIUS_M
    y_rad = pos_ned_m[1] / EARTH_RADIUS_M
    c = math.sqrt(x_rad * x_rad + y_rad * y_rad)
    if c < 1e-15:
        lat, lon = lat0, lon0
    else:
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x_rad * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(
            y_rad * sin_c, c * math.cos(lat0) * cos_c - x_rad * math.sin(lat0) * sin_c
        )
    return (math.degrees(lat), math.degrees(lon), home_alt_m - pos_ned_m[2])


def geodetic_to_ned(
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    home_lat_deg: float,
    home_lon_deg: float,
    home_alt_m: float,
) -> Vec3:
    """Inverse of :func:`ned_to_geodetic`: (lat, lon, alt) -> local NED [m]."""
    lat0 = math.radians(home_lat_deg)
    lon0 = math.radians(home_lon_deg)
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    cos_d_lon = math.cos(lon - lon0)
    arg = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * cos_d_lon
    arg = max(-1.0, min(1.0, arg))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 1e-15 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * cos_d_lon)
    east = k * math.cos(lat) * math.sin(lon - lon0)
    return (north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, home_alt_m - alt_m)
