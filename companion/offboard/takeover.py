"""The setpoint an airborne vehicle gets while PX4 takes over (Land, Hold, a failsafe).

Between the companion's decision to hand a vehicle to PX4 and PX4 confirming the new mode, the
lifecycle keeps streaming (PX4 must never be left in Offboard without setpoints).  What it
streams matters when the command is lost: a *level* attitude at hover thrust brakes nothing,
and a vehicle on a 1 m/s lane coasts on at that speed until a resent NAV_LAND gets through
(the fault table's 0.5 s bursts: a leader coasted 1 m towards a neighbour, 0.35 m apart).  So
the takeover setpoint brakes: the attitude of a horizontal acceleration ``-k v`` (bounded tilt),
thrust for zero vertical acceleration plus a damping of the vertical speed.  Only on fresh
velocity: on a stale one (telemetry lost too) it is level, as before, since braking on a
velocity that is no longer true could push the vehicle the other way.
"""

from __future__ import annotations

import math

#: Velocity feedback of the braking setpoint [1/s]: 1 m/s asks for 1.5 m/s^2.
BRAKE_GAIN_PER_S = 1.5
#: Vertical speed damping [1/s]: 1 m/s of climb asks for 1 m/s^2 downwards.
BRAKE_GAIN_Z_PER_S = 1.0
#: Largest tilt of the braking setpoint [rad] (~2.1 m/s^2 of horizontal deceleration).
BRAKE_MAX_TILT_RAD = math.radians(12.0)
#: A velocity older than this [s] is not braked on (level setpoint instead).
BRAKE_MAX_VELOCITY_AGE_S = 0.3


def brake_setpoint(vel_enu_m_s: tuple[float, float, float] | None, velocity_age_s: float,
                   yaw_enu_rad: float, hover_thrust: float,
                   gravity_m_s2: float = 9.81) -> tuple[float, tuple[float, float, float]]:
    """Return ``(normalized thrust, (roll, pitch, yaw) [rad; body FLU in ENU])`` (module doc).

    ``hover_thrust`` is PX4's normalized hover thrust (1 g of specific force); the returned
    thrust is on the same linear scale, clipped to [0, 1].
    """
    if vel_enu_m_s is None or not velocity_age_s <= BRAKE_MAX_VELOCITY_AGE_S:
        return hover_thrust, (0.0, 0.0, yaw_enu_rad)
    vx, vy, vz = (float(v) for v in vel_enu_m_s)
    if not math.isfinite(vx + vy + vz):
        return hover_thrust, (0.0, 0.0, yaw_enu_rad)
    g = gravity_m_s2
    ax, ay = -BRAKE_GAIN_PER_S * vx, -BRAKE_GAIN_PER_S * vy
    az = g - BRAKE_GAIN_Z_PER_S * vz                        # specific force along z
    az = min(max(az, 0.5 * g), 1.5 * g)
    a_max = az * math.tan(BRAKE_MAX_TILT_RAD)
    a_h = math.hypot(ax, ay)
    if a_h > a_max:
        ax, ay = ax * a_max / a_h, ay * a_max / a_h
    # heading frame (R = Rz(yaw) Ry(pitch) Rx(roll)): body z = (cr sp, -sr, cr cp) there
    cy, sy = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    a_fwd = cy * ax + sy * ay
    a_left = -sy * ax + cy * ay
    f = math.sqrt(a_fwd * a_fwd + a_left * a_left + az * az)
    roll = math.asin(-a_left / f)
    pitch = math.atan2(a_fwd, az)
    thrust = min(max(hover_thrust * f / g, 0.0), 1.0)
    return thrust, (roll, pitch, yaw_enu_rad)
