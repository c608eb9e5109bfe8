"""Frame and attitude conversions: the only place where NED/FRD appears.

Conventions (see docs/architecture.md, "Frames"):

* World frame of the control core: ENU (x East, y North, z Up), the paper's z-up frame.
* Body frame of the control core: FLU (x Forward, y Left, z Up).
* MAVLink / PX4 world frame: local NED; body frame: FRD.
* Euler angles are intrinsic Z-Y-X (yaw, then pitch, then roll):
  ``R_body2world = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.  In ENU/FLU a positive pitch tips the
  nose *down* (thrust then accelerates the vehicle forward, as in the paper's eq. (1)); in
  NED/FRD a positive pitch is nose *up*.
* ``R_a2b @ v_a == v_b``.  A quaternion named ``q_a2b_wxyz`` is Hamilton, scalar first, and
  rotates vectors the same way as ``R_a2b``.  MAVLink's "quaternion from MAV_FRAME_LOCAL_NED
  to MAV_FRAME_BODY_FRD" is, in this naming, ``q_frd2ned_wxyz``: it maps body vectors into NED.

Transport code calls these at the MAVLink boundary (the companion's codec and state estimate,
the plant's MAVLink side); nothing in guidance, formation control or dynamics imports this
module's NED helpers.  Companion and plant share this one module, so a sign error here would
cancel between them: ``tests/companion/test_frames.py`` pins it to PX4's observed attitudes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np

#: a vector or quaternion argument: an array or any sequence of floats
Vec: TypeAlias = "np.ndarray | Sequence[float]"

__all__ = [
    "Q_ENU2NED_WXYZ", "Q_FRD2FLU_WXYZ", "R_ENU2NED", "R_FRD2FLU", "wrap_pi",
    "enu_to_ned", "ned_to_enu", "flu_to_frd", "frd_to_flu",
    "quat_mul", "quat_conj", "quat_normalize", "quat_to_rotmat", "euler_zyx_to_quat",
    "quat_to_euler_zyx", "euler_zyx_to_rotmat", "q_flu2enu_to_q_frd2ned",
    "q_frd2ned_to_q_flu2enu", "euler_enu_to_ned", "euler_ned_to_enu",
    "euler_rates_to_body_rates", "body_rates_to_euler_rates",
    "geodetic_to_ecef", "geodetic_to_enu", "enu_to_geodetic",
]

# Static rotations as quaternions (w, x, y, z).
_S = math.sqrt(0.5)
Q_ENU2NED_WXYZ = np.array([0.0, _S, _S, 0.0])  # pi about (x+y)/sqrt(2): swaps x/y, flips z
Q_FRD2FLU_WXYZ = np.array([0.0, 1.0, 0.0, 0.0])  # pi about x: flips y and z (self-inverse)

R_ENU2NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_FRD2FLU = np.diag([1.0, -1.0, -1.0])


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


# --- vectors ---------------------------------------------------------------------------------

def enu_to_ned(v_enu: Vec) -> np.ndarray:
    """World vector ENU -> NED (position, velocity, acceleration, force)."""
    v = np.asarray(v_enu, dtype=float)
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v_ned: Vec) -> np.ndarray:
    """World vector NED -> ENU.  The map is its own inverse."""
    v = np.asarray(v_ned, dtype=float)
    return np.array([v[1], v[0], -v[2]])


def flu_to_frd(v_flu: Vec) -> np.ndarray:
    """Body vector FLU -> FRD (angular rate, body force, torque)."""
    v = np.asarray(v_flu, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


def frd_to_flu(v_frd: Vec) -> np.ndarray:
    """Body vector FRD -> FLU.  The map is its own inverse."""
    v = np.asarray(v_frd, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


# --- quaternions (Hamilton, w x y z) -------------------------------------------------------

def quat_mul(q1_wxyz: Vec, q2_wxyz: Vec) -> np.ndarray:
    """Hamilton product q1 * q2 (apply q2 first, then q1)."""
    w1, x1, y1, z1 = q1_wxyz
    w2, x2, y2, z2 = q2_wxyz
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def quat_conj(q_wxyz: Vec) -> np.ndarray:
    """Conjugate (= inverse for a unit quaternion)."""
    return np.array([q_wxyz[0], -q_wxyz[1], -q_wxyz[2], -q_wxyz[3]])


def quat_normalize(q_wxyz: Vec) -> np.ndarray:
    """Return the unit quaternion with non-negative scalar part (q and -q: same rotation)."""
    q = np.asarray(q_wxyz, dtype=float)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} has no direction (norm {n})")
    q = q / n
    return -q if q[0] < 0.0 else q


def quat_to_rotmat(q_a2b_wxyz: Vec) -> np.ndarray:
    """Rotation matrix ``R_a2b`` of a unit quaternion ``q_a2b``."""
    w, x, y, z = q_a2b_wxyz
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_zyx_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``q_body2world_wxyz`` of Z-Y-X Euler angles (either frame pair, same formula)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def quat_to_euler_zyx(q_body2world_wxyz: Vec) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a unit quaternion; pitch clamped at +-pi/2."""
    w, x, y, z = q_body2world_wxyz
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_zyx_to_rotmat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``R_body2world = Rz(yaw) Ry(pitch) Rx(roll)``; column 3 is the thrust axis of eq. (1)."""
    return quat_to_rotmat(euler_zyx_to_quat(roll_rad, pitch_rad, yaw_rad))


# --- attitude between the core's ENU/FLU and MAVLink's NED/FRD -----------------------------

def q_flu2enu_to_q_frd2ned(q_flu2enu_wxyz: Vec) -> np.ndarray:
    """Attitude of the core (body FLU in ENU) -> MAVLink attitude (body FRD in NED)."""
    q = quat_mul(quat_mul(Q_ENU2NED_WXYZ, q_flu2enu_wxyz), Q_FRD2FLU_WXYZ)
    return quat_normalize(q)


def q_frd2ned_to_q_flu2enu(q_frd2ned_wxyz: Vec) -> np.ndarray:
    """MAVLink attitude (body FRD in NED) -> core attitude (body FLU in ENU)."""
    # Both static rotations are self-inverse, so the same sandwich inverts the map.
    q = quat_mul(quat_mul(Q_ENU2NED_WXYZ, q_frd2ned_wxyz), Q_FRD2FLU_WXYZ)
    return quat_normalize(q)


def euler_enu_to_ned(roll_rad: float, pitch_rad: float,
                     yaw_rad: float) -> tuple[float, float, float]:
    """ENU/FLU Z-Y-X Euler angles -> NED/FRD Z-Y-X Euler angles: (roll, -pitch, pi/2 - yaw)."""
    return roll_rad, -pitch_rad, wrap_pi(math.pi / 2 - yaw_rad)


def euler_ned_to_enu(roll_rad: float, pitch_rad: float,
                     yaw_rad: float) -> tuple[float, float, float]:
    """NED/FRD Z-Y-X Euler angles -> ENU/FLU Z-Y-X Euler angles (same map, self-inverse)."""
    return roll_rad, -pitch_rad, wrap_pi(math.pi / 2 - yaw_rad)


# --- Euler rates and body rates ---------------------------------------------------------------

def euler_rates_to_body_rates(euler_rad: Vec, euler_rate_rad_s: Vec) -> np.ndarray:
    """Body angular rate [rad/s; same body frame as the Euler angles] of Z-Y-X Euler rates."""
    roll, pitch, _ = euler_rad
    droll, dpitch, dyaw = euler_rate_rad_s
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return np.array([
        droll - sp * dyaw,
        cr * dpitch + sr * cp * dyaw,
        -sr * dpitch + cr * cp * dyaw,
    ])


def body_rates_to_euler_rates(euler_rad: Vec, body_rate_rad_s: Vec) -> np.ndarray:
    """Z-Y-X Euler rates [rad/s] of a body angular rate (singular at pitch = +-90 deg)."""
    roll, pitch, _ = euler_rad
    p, q, r = body_rate_rad_s
    sr, cr = math.sin(roll), math.cos(roll)
    tp, cp = math.tan(pitch), math.cos(pitch)
    return np.array([
        p + sr * tp * q + cr * tp * r,
        cr * q - sr * r,
        (sr * q + cr * r) / cp,
    ])


# --- geodetic <-> local tangent plane (WGS-84) ------------------------------------------------

_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True, slots=True)
class GeodeticOrigin:
    """WGS-84 point of the ENU origin [deg, deg, m AMSL].

    It is the mission's ``field.geodetic_origin``, the companion's frame anchor and the plant's
    home.  One type, shared by both sides.
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """WGS-84 geodetic (deg, deg, m above ellipsoid) -> ECEF [m]."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * math.sin(lat) ** 2)
    return np.array([
        (n + alt_m) * math.cos(lat) * math.cos(lon),
        (n + alt_m) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - _WGS84_E2) + alt_m) * math.sin(lat),
    ])


def _ecef2enu_matrix(lat_deg: float, lon_deg: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float,
                    origin_lat_deg: float, origin_lon_deg: float,
                    origin_alt_m: float) -> np.ndarray:
    """Geodetic point -> ENU [m] in the tangent plane at the origin."""
    d = geodetic_to_ecef(lat_deg, lon_deg, alt_m) - geodetic_to_ecef(
        origin_lat_deg, origin_lon_deg, origin_alt_m)
    return _ecef2enu_matrix(origin_lat_deg, origin_lon_deg) @ d


def enu_to_geodetic(pos_enu_m: Vec, origin_lat_deg: float, origin_lon_deg: float,
                    origin_alt_m: float) -> tuple[float, float, float]:
    """ENU [m] in the tangent plane at the origin -> geodetic (deg, deg, m).

    Iterative, exact to um.
    """
    ecef = geodetic_to_ecef(origin_lat_deg, origin_lon_deg, origin_alt_m) + \
        _ecef2enu_matrix(origin_lat_deg, origin_lon_deg).T @ np.asarray(pos_enu_m, dtype=float)
    x, y, z = ecef
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - _WGS84_E2))
    alt = 0.0
    for _ in range(6):
        n = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * math.sin(lat) ** 2)
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - _WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt
