"""PX4-faithful multicopter position controller, written in ENU / z-up.

It has the structure of PX4's ``mc_pos_control`` ``PositionControl``; ENU / z-up means no frame
conversion is needed here.

Structure, as in PX4 (learned from its source, not copied), per control update:

1. position P: ``v_sp = v_ff + MPC_XY_P (p_sp - p)`` (z: ``MPC_Z_P``); the horizontal
   velocity setpoint is limited to ``MPC_XY_VEL_MAX`` *prioritising the position correction*
   (PX4's ``constrainXY``: the P part is kept, the feed-forward is cut first); the vertical one
   to ``[-MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP]``;
2. velocity PID: ``a_sp = a_ff + VEL_P (v_sp - v) + int - VEL_D dv/dt`` (``MPC_XY_VEL_*_ACC``,
   ``MPC_Z_VEL_*_ACC``; the derivative acts on the measured velocity only);
3. acceleration -> thrust: the thrust direction is ``(a_x, a_y, g)`` normalised (horizontal
   acceleration decoupled from the vertical one), its tilt limited to ``MPC_TILTMAX_AIR``; the
   collective normalised thrust is ``MPC_THR_HOVER (1 + a_z / g)`` divided by the cosine of
   the tilt, at least ``MPC_THR_MIN``;
4. saturation: vertical thrust first, keeping ``MPC_THR_XY_MARG`` of horizontal margin, within
   ``MPC_THR_MAX``; the horizontal part gets what is left;
5. anti-windup: horizontal tracking anti-windup (the velocity error fed to the integral is
   reduced by ``2 / VEL_P`` times the acceleration that could not be produced); vertical:
   no integration while the thrust is at a limit and the error pushes further into it.

Output: normalised thrust vector (z-up) -> collective thrust [0, 1] and the attitude whose
body z axis points along it with the yaw setpoint (PX4's ``bodyzToAttitude``), here as ZYX
Euler angles (FLU in ENU) for the plant's attitude loop.  Defaults are PX4's parameter
defaults (``PositionGains``); ``MPC_THR_HOVER`` is the controller's belief of the hover thrust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G_M_S2 = 9.80665       # CONSTANTS_ONE_G


@dataclass(frozen=True, slots=True)
class Px4PositionParams:
    """PX4 parameter defaults (PX4 main, ``mc_pos_control_params.c`` / multicopter module)."""

    mpc_xy_p: float = 0.95
    mpc_z_p: float = 1.0
    mpc_xy_vel_p_acc: float = 1.8
    mpc_xy_vel_i_acc: float = 0.4
    mpc_xy_vel_d_acc: float = 0.2
    mpc_z_vel_p_acc: float = 4.0
    mpc_z_vel_i_acc: float = 2.0
    mpc_z_vel_d_acc: float = 0.0
    mpc_xy_vel_max: float = 12.0
    mpc_z_vel_max_up: float = 3.0
    mpc_z_vel_max_dn: float = 1.5
    mpc_tiltmax_air_deg: float = 45.0
    mpc_thr_min: float = 0.05
    mpc_thr_max: float = 1.0
    mpc_thr_hover: float = 0.5
    mpc_thr_xy_marg: float = 0.3

    def __post_init__(self) -> None:
        for name in ("mpc_xy_p", "mpc_z_p", "mpc_xy_vel_p_acc", "mpc_z_vel_p_acc",
                     "mpc_xy_vel_max", "mpc_z_vel_max_up", "mpc_z_vel_max_dn"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"Px4PositionParams.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.mpc_thr_hover < 1.0:
            raise ValueError(f"Px4PositionParams.mpc_thr_hover must be in (0, 1), got "
                             f"{self.mpc_thr_hover}")
        if not 0.0 < self.mpc_tiltmax_air_deg < 90.0:
            raise ValueError("Px4PositionParams.mpc_tiltmax_air_deg must be in (0, 90), got "
                             f"{self.mpc_tiltmax_air_deg}")


def _constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """Limit ``v0 + v1`` to ``vmax`` like PX4's ``ControlMath::constrainXY``.

    ``v0`` (the position correction) is kept whole if it fits and ``v1`` (the feed-forward) cut.
    """
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    # largest s in [0, 1] with |v0 + s v1| = vmax
    a = v1x * v1x + v1y * v1y
    b = 2.0 * (v0x * v1x + v0y * v1y)
    c = n0 * n0 - vmax * vmax
    s = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return v0x + s * v1x, v0y + s * v1y


def _zero_nan(v: float) -> float:
    return 0.0 if math.isnan(v) else v


def _add_if_not_nan(setpoint: float, addition: float) -> float:
    """PX4's ``ControlMath::addIfNotNan``: the sum, or whichever of the two is a number."""
    if math.isnan(setpoint):
        return addition
    if math.isnan(addition):
        return setpoint
    return setpoint + addition


def setpoint_valid(pos_sp, vel_sp, acc_sp) -> bool:
    """Check the setpoint as PX4's ``PositionControl::_inputValid`` does.

    Valid: every axis has a position, velocity or acceleration setpoint, and x and y come in
    pairs for each of the three.
    """
    for k in range(3):
        if math.isnan(pos_sp[k]) and math.isnan(vel_sp[k]) and math.isnan(acc_sp[k]):
            return False
    return all(math.isnan(v[0]) == math.isnan(v[1]) for v in (pos_sp, vel_sp, acc_sp))


class Px4PositionControl:
    """One vehicle's position controller with its integrator and velocity-derivative state."""

    def __init__(self, params: Px4PositionParams = Px4PositionParams()) -> None:
        self.p = params
        self.vel_int = [0.0, 0.0, 0.0]
        self._vel_prev: tuple[float, float, float] | None = None
        self.last_vel_sp = (0.0, 0.0, 0.0)
        self.last_acc_sp = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        """Clear the velocity integrator and the derivative's previous velocity."""
        self.vel_int = [0.0, 0.0, 0.0]
        self._vel_prev = None

    def update(self, dt_s: float, pos, vel, pos_sp, vel_ff, acc_ff, yaw_sp_rad: float
               ) -> tuple[float, tuple[float, float, float]]:
        """``(thrust_norm in [0, 1], (roll, pitch, yaw) [rad; FLU in ENU])``.

        A NaN setpoint component is "not controlled", as in PX4 (``addIfNotNan``): a NaN
        position adds no P term, a NaN velocity no feed-forward, a NaN acceleration no
        feed-forward; an axis must keep at least one of the three (:func:`setpoint_valid`).
        With every component finite the arithmetic is the same as without NaN handling.
        """
        p = self.p
        # 1. position P with velocity limits
        v0x = p.mpc_xy_p * (pos_sp[0] - pos[0])
        v0y = p.mpc_xy_p * (pos_sp[1] - pos[1])
        fx, fy = vel_ff[0], vel_ff[1]
        if math.isnan(v0x) and math.isnan(fx):
            vsx, vsy = math.nan, math.nan       # x and y come in pairs (setpoint_valid)
        else:
            vsx, vsy = _constrain_xy(_zero_nan(v0x), _zero_nan(v0y), _zero_nan(fx),
                                     _zero_nan(fy), p.mpc_xy_vel_max)
        vz = _add_if_not_nan(vel_ff[2], p.mpc_z_p * (pos_sp[2] - pos[2]))
        vsz = vz if math.isnan(vz) else min(max(vz, -p.mpc_z_vel_max_dn), p.mpc_z_vel_max_up)
        self.last_vel_sp = (vsx, vsy, vsz)
        # 2. velocity PID (D on the measured velocity)
        if self._vel_prev is None or dt_s <= 0.0:
            vdot = (0.0, 0.0, 0.0)
        else:
            vdot = tuple((vel[k] - self._vel_prev[k]) / dt_s for k in range(3))
        self._vel_prev = (float(vel[0]), float(vel[1]), float(vel[2]))
        err = [vsx - vel[0], vsy - vel[1], vsz - vel[2]]
        kp = (p.mpc_xy_vel_p_acc, p.mpc_xy_vel_p_acc, p.mpc_z_vel_p_acc)
        ki = (p.mpc_xy_vel_i_acc, p.mpc_xy_vel_i_acc, p.mpc_z_vel_i_acc)
        kd = (p.mpc_xy_vel_d_acc, p.mpc_xy_vel_d_acc, p.mpc_z_vel_d_acc)
        acc = [acc_ff[k] if math.isnan(err[k]) else
               _zero_nan(acc_ff[k]) + kp[k] * err[k] + self.vel_int[k] - kd[k] * vdot[k]
               for k in range(3)]
        err = [_zero_nan(e) for e in err]        # PX4: the integral never takes a NaN
        self.last_acc_sp = (acc[0], acc[1], acc[2])
        # 3. acceleration -> thrust vector (normalised, z-up)
        bx, by, bz = acc[0], acc[1], G_M_S2     # direction of (a_x, a_y, g), z-up
        n = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / n, by / n, bz / n
        tilt_max = math.radians(p.mpc_tiltmax_air_deg)
        tilt = math.acos(max(-1.0, min(1.0, bz)))
        if tilt > tilt_max:
            h = math.hypot(bx, by)
            bx, by = bx / h * math.sin(tilt_max), by / h * math.sin(tilt_max)
            bz = math.cos(tilt_max)
        coll = (acc[2] * (p.mpc_thr_hover / G_M_S2) + p.mpc_thr_hover) / bz
        coll = max(coll, p.mpc_thr_min)
        tx, ty, tz = bx * coll, by * coll, bz * coll
        # 4. saturation: vertical first with a horizontal margin
        txy = math.hypot(tx, ty)
        tmax2 = p.mpc_thr_max * p.mpc_thr_max
        alloc_xy = min(txy, p.mpc_thr_xy_marg)
        tz = min(tz, math.sqrt(max(tmax2 - alloc_xy * alloc_xy, 0.0)))
        rem = tmax2 - tz * tz
        txy_max = math.sqrt(rem) if rem > 0.0 else 0.0
        if txy > txy_max:
            tx, ty = tx / txy * txy_max, ty / txy * txy_max
        # 5. anti-windup and integration
        if dt_s > 0.0:
            ax_prod = tx * (G_M_S2 / p.mpc_thr_hover)
            ay_prod = ty * (G_M_S2 / p.mpc_thr_hover)
            if acc[0] * acc[0] + acc[1] * acc[1] > ax_prod * ax_prod + ay_prod * ay_prod:
                lim_x, lim_y = ax_prod, ay_prod
            else:
                lim_x, lim_y = acc[0], acc[1]
            arw = 2.0 / p.mpc_xy_vel_p_acc
            err[0] -= arw * (acc[0] - lim_x)
            err[1] -= arw * (acc[1] - lim_y)
            if (tz <= p.mpc_thr_min and err[2] <= 0.0) or (tz >= p.mpc_thr_max and err[2] >= 0.0):
                err[2] = 0.0
            for k in range(3):
                self.vel_int[k] += err[k] * ki[k] * dt_s
        # thrust vector -> collective thrust and attitude (body z along it, yaw = yaw_sp)
        thrust = math.sqrt(tx * tx + ty * ty + tz * tz)
        c, s = math.cos(yaw_sp_rad), math.sin(yaw_sp_rad)
        ux = (c * tx + s * ty) / thrust
        uy = (-s * tx + c * ty) / thrust
        uz = tz / thrust
        roll = math.asin(max(-1.0, min(1.0, -uy)))
        pitch = math.atan2(ux, uz)
        return thrust, (roll, pitch, yaw_sp_rad)
