"""Simple position controller for the emulated PX4 auto modes (Hold, Takeoff, Land, Return).

Not PX4's ``mc_pos_control``: a P position / PD velocity loop giving a desired acceleration,
turned into collective thrust and roll/pitch exactly like the paper's eq. (4).  Output is the
same attitude + thrust setpoint an offboard client would send, so the plant's inner loop runs
unchanged in every mode.  Pure function, ENU/FLU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PositionGains:
    """Gains and limits of the simple position controller (PX4 MPC_* defaults) [1/s, m/s]."""

    kp_xy_1_s: float = 0.95          # PX4 MPC_XY_P default
    kp_z_1_s: float = 1.0            # PX4 MPC_Z_P default
    kv_xy_1_s: float = 1.8           # PX4 MPC_XY_VEL_P_ACC default
    kv_z_1_s: float = 4.0            # PX4 MPC_Z_VEL_P_ACC default
    max_vel_xy_m_s: float = 5.0      # overridden by MPC_XY_CRUISE
    max_vel_up_m_s: float = 3.0      # MPC_Z_VEL_MAX_UP
    max_vel_down_m_s: float = 1.5    # MPC_Z_VEL_MAX_DN
    max_tilt_rad: float = math.radians(35.0)


def position_control(pos_enu_m, vel_enu_m_s, pos_ref_enu_m, vel_ff_enu_m_s, yaw_ref_rad: float,
                     mass_kg: float, gravity_m_s2: float, gains: PositionGains
                     ) -> tuple[float, tuple[float, float, float]]:
    """(thrust_n, (roll, pitch, yaw) [rad; FLU in ENU]) that drive the vehicle to ``pos_ref``.

    ``pos_ref`` components may be NaN: that axis is then velocity-controlled with the feed
    forward alone (used for landing descent).
    """
    vel_sp = [0.0, 0.0, 0.0]
    for k in range(3):
        ff = vel_ff_enu_m_s[k]
        if math.isnan(pos_ref_enu_m[k]):
            vel_sp[k] = ff
        else:
            kp = gains.kp_z_1_s if k == 2 else gains.kp_xy_1_s
            vel_sp[k] = ff + kp * (pos_ref_enu_m[k] - pos_enu_m[k])
    vxy = math.hypot(vel_sp[0], vel_sp[1])
    if vxy > gains.max_vel_xy_m_s:
        s = gains.max_vel_xy_m_s / vxy
        vel_sp[0] *= s
        vel_sp[1] *= s
    vel_sp[2] = min(max(vel_sp[2], -gains.max_vel_down_m_s), gains.max_vel_up_m_s)
    acc = [gains.kv_xy_1_s * (vel_sp[0] - vel_enu_m_s[0]),
           gains.kv_xy_1_s * (vel_sp[1] - vel_enu_m_s[1]),
           gains.kv_z_1_s * (vel_sp[2] - vel_enu_m_s[2])]
    # Specific force the rotors must produce (z-up), with a tilt limit.
    fz = max(acc[2] + gravity_m_s2, 0.2 * gravity_m_s2)
    fxy_max = fz * math.tan(gains.max_tilt_rad)
    fxy = math.hypot(acc[0], acc[1])
    fx, fy = acc[0], acc[1]
    if fxy > fxy_max:
        fx *= fxy_max / fxy
        fy *= fxy_max / fxy
    f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    c, s = math.cos(yaw_ref_rad), math.sin(yaw_ref_rad)
    ux = (c * fx + s * fy) / f_norm      # thrust axis in the yaw-aligned frame
    uy = (-s * fx + c * fy) / f_norm
    uz = fz / f_norm
    roll = math.asin(max(-1.0, min(1.0, -uy)))
    pitch = math.atan2(ux, uz)           # FLU/ENU: positive pitch tilts thrust forward
    return mass_kg * f_norm, (roll, pitch, yaw_ref_rad)
