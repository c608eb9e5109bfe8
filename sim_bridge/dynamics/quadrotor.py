"""The eq. (1) quadrotor plant for N vehicles, integrated with fixed-step RK4 in one numba call.

Per physics step (default 1 kHz) and vehicle, ``_fleet_kernel`` runs the inner loop
(``sim_bridge.autopilot.inner_loop``) on the held setpoint, holds the motor commands over the
step, and integrates the 16-state row (eq. (1) + first-order motor lag) with RK4, the wind
evaluated at t, t + dt/2 and t + dt.  Then ground contact: the vehicle cannot sink below
z = 0; on the ground with net upward force <= 0 it is ``landed`` (velocity, roll, pitch and
rates are held at zero: no sliding, no tipping; yaw keeps its value).

The ``px4`` inner loop's kernel (``_fleet_kernel_px4``) integrates the rigid body on body rates
with a unit quaternion (`rigid_deriv`, no trigonometry in the RK4 stages) and its wind samples
come from `wind_samples`; the row keeps Euler angles and Euler rates for its readers.

Eq. (1) is integrated as printed except for the rotational drag, which acts on
``rate*|rate|`` (the printed ``-k rate^2`` would push the vehicle faster when the rate is
negative) -- see docs/notes/dynamics.md.
"""

from __future__ import annotations

import math
import time
from enum import IntEnum
from typing import Any

import numpy as np

from flightcore.jit import kernel
from flightcore.vehicle import (
    P_ARM,
    P_G,
    P_JR,
    P_JX,
    P_JY,
    P_JZ,
    P_KAPPA,
    P_KF,
    P_KPHI,
    P_KPSI,
    P_KTHETA,
    P_KWX,
    P_KWY,
    P_KWZ,
    P_KX,
    P_KY,
    P_KZ,
    P_MASS,
    P_TAU_M,
    P_TMAX,
    QuadrotorParams,
)
from sim_bridge.autopilot.estimator import EstimateErrors, EstimatorConfig, advance_errors
from sim_bridge.autopilot.inner_loop import (
    KIND_PX4,
    MEM_WIDTH,
    MODE_ATTITUDE,
    MODE_DISARMED,
    MODE_RATES,
    InnerLoopConfig,
    inner_loop_step,
    reset_memory,
    wrap_pi,
)
from sim_bridge.autopilot.px4_control import (
    N_PXM,
    X_RATE_HZ,
    Y_ACC,
    Y_CMD,
    Y_EERR,
    Y_RSP,
    Y_TQ,
    default_px4_param_array,
    euler_rates_to_body,
    euler_to_quat,
    px4_cycle_due,
    px4_param_array,
    px4_reset,
    px4_update,
)
from sim_bridge.dynamics.state import STATE_WIDTH, VehicleState, pack, unpack
from sim_bridge.dynamics.wind import WindModel, no_wind, wind_eval, wind_samples

# LLVM fast-math subset without nnan/ninf (the paper variant uses k_max = inf).
_FASTMATH = {"contract", "nsz", "arcp", "reassoc", "afn"}

__all__ = ["Fleet", "SetpointMode", "ATTITUDE", "RATES", "DISARMED", "eq1_rhs", "rigid_deriv",
           "bench_fleet"]


class SetpointMode(IntEnum):
    """Inner-loop setpoint modes (values are the kernel's ``MODE_*``)."""

    DISARMED = MODE_DISARMED
    ATTITUDE = MODE_ATTITUDE
    RATES = MODE_RATES


ATTITUDE = SetpointMode.ATTITUDE
RATES = SetpointMode.RATES
DISARMED = SetpointMode.DISARMED

_MODES = {MODE_DISARMED, MODE_ATTITUDE, MODE_RATES}
SP_WIDTH = 8          # setpoint row: [mode, thrust_n, a0, a1, a2, 0, 0, 0]
_LANDED_EPS_M = 1e-9


@kernel(fastmath=_FASTMATH)
def eq1_rhs(x: np.ndarray, motor_cmd: np.ndarray, w: np.ndarray, par: np.ndarray,
            dx: np.ndarray) -> None:
    """Time derivative of the 16-state row: eq. (1) with eq. (2) inputs + motor lag.

    ``w`` = [F_enu (3) N, tau_body (3) N m] is d_ext.  Writes into ``dx``.
    """
    m = par[P_MASS]
    jx, jy, jz = par[P_JX], par[P_JY], par[P_JZ]
    l = par[P_ARM]
    t1, t2, t3, t4 = x[12], x[13], x[14], x[15]
    uz = t1 + t2 + t3 + t4
    u_phi = l * (-t1 + t2 + t3 - t4)
    u_theta = l * (t1 - t2 + t3 - t4)
    u_psi = par[P_KAPPA] * (-t1 - t2 + t3 + t4)
    kf = par[P_KF]
    wb = 0.0
    if t1 > 0.0:
        wb += math.sqrt(t1 / kf)
    if t2 > 0.0:
        wb += math.sqrt(t2 / kf)
    if t3 > 0.0:
        wb -= math.sqrt(t3 / kf)
    if t4 > 0.0:
        wb -= math.sqrt(t4 / kf)
    phi, theta, psi = x[6], x[7], x[8]
    p, q, r = x[9], x[10], x[11]
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    dx[3] = ((cph * sth * cps + sph * sps) * uz - par[P_KX] * x[3] + w[0]) / m
    dx[4] = ((cph * sth * sps - sph * cps) * uz - par[P_KY] * x[4] + w[1]) / m
    dx[5] = ((cph * cth) * uz - par[P_KZ] * x[5] + w[2]) / m - par[P_G]
    dx[6] = p
    dx[7] = q
    dx[8] = r
    jr = par[P_JR]
    dx[9] = ((jy - jz) * q * r - jr * q * wb - par[P_KPHI] * p * abs(p) + u_phi + w[3]) / jx
    dx[10] = ((jz - jx) * p * r + jr * p * wb - par[P_KTHETA] * q * abs(q) + u_theta + w[4]) / jy
    dx[11] = ((jx - jy) * p * q - par[P_KPSI] * r * abs(r) + u_psi + w[5]) / jz
    inv_tau = 1.0 / par[P_TAU_M]
    for i in range(4):
        dx[12 + i] = (motor_cmd[i] - x[12 + i]) * inv_tau


@kernel(fastmath=_FASTMATH)
def _fleet_kernel(states, mem, setpoints, landed, accel, motor_cmd, motor_eff, par, cfg,
                  wind_kind, wind_par, wind_table, work, k0, dt, n_steps):
    """Advance every vehicle ``n_steps`` physics steps (see module docstring).

    ``work``: scratch of at least ``WORK_WIDTH`` floats (a kernel allocates nothing).
    """
    n_veh = states.shape[0]
    k1 = work[0:16]
    k2 = work[16:32]
    k3 = work[32:48]
    k4 = work[48:64]
    xt = work[64:80]
    w0 = work[80:86]
    wh = work[86:92]
    w1 = work[92:98]
    cmd = work[98:102]
    scratch = work[102:118]
    m = par[P_MASS]
    g = par[P_G]
    for step in range(n_steps):
        t = (k0 + step) * dt
        wind_eval(wind_kind, wind_par, wind_table, t, w0)
        wind_eval(wind_kind, wind_par, wind_table, t + 0.5 * dt, wh)
        wind_eval(wind_kind, wind_par, wind_table, t + dt, w1)
        for i in range(n_veh):
            x = states[i]
            inner_loop_step(int(setpoints[i, 0]), setpoints[i], x, landed[i] > 0.5, par, cfg,
                            mem[i], dt, scratch, cmd)
            for j in range(4):
                cmd[j] *= motor_eff[i, j]
                motor_cmd[i, j] = cmd[j]
            eq1_rhs(x, cmd, w0, par, k1)
            for j in range(16):
                xt[j] = x[j] + 0.5 * dt * k1[j]
            eq1_rhs(xt, cmd, wh, par, k2)
            for j in range(16):
                xt[j] = x[j] + 0.5 * dt * k2[j]
            eq1_rhs(xt, cmd, wh, par, k3)
            for j in range(16):
                xt[j] = x[j] + dt * k3[j]
            eq1_rhs(xt, cmd, w1, par, k4)
            for j in range(16):
                x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            for j in range(3):
                accel[i, j] = (k1[3 + j] + 2.0 * k2[3 + j] + 2.0 * k3[3 + j] + k4[3 + j]) / 6.0
            x[8] = wrap_pi(x[8])
            # ground contact
            if x[2] <= _LANDED_EPS_M:
                uz = x[12] + x[13] + x[14] + x[15]
                f_up = uz * math.cos(x[6]) * math.cos(x[7]) + w1[2] - m * g
                if f_up <= 0.0:
                    landed[i] = 1.0
                    x[2] = 0.0
                    for j in (3, 4, 5, 6, 7, 9, 10, 11):
                        x[j] = 0.0
                    accel[i, 0] = 0.0
                    accel[i, 1] = 0.0
                    accel[i, 2] = 0.0
                else:
                    landed[i] = 0.0
                    if x[2] < 0.0:
                        x[2] = 0.0
                        if x[5] < 0.0:
                            x[5] = 0.0
            else:
                landed[i] = 0.0


@kernel(fastmath=_FASTMATH)
def rigid_constants(par: np.ndarray):
    """Return the constants `rigid_deriv` reads, as a tuple (a register copy of ``par``).

    Slot 7 is 1 / sqrt(k_f) (a rotor's speed is sqrt(thrust) times it).
    """
    return (par[P_MASS], par[P_JX], par[P_JY], par[P_JZ], par[P_ARM], par[P_KAPPA], par[P_JR],
            1.0 / math.sqrt(par[P_KF]), par[P_KX], par[P_KY], par[P_KZ], par[P_KPHI],
            par[P_KTHETA], par[P_KPSI], par[P_KWX], par[P_KWY], par[P_KWZ], par[P_G],
            1.0 / par[P_TAU_M])


@kernel(fastmath=_FASTMATH, inline="always")
def rigid_deriv(s, cmd, w, c):
    """Return the time derivative of the rigid-body state ``s`` for the ``px4`` inner loop.

    ``s`` = (pos 3 [m; ENU], vel 3 [m/s], unit quaternion w, x, y, z (body FLU -> ENU), body
    rates p, q, r [rad/s; FLU], rotor thrusts 4 [N]); ``cmd`` the 4 commanded thrusts [N],
    ``w`` = d_ext (F_enu 3 [N], tau_body 3 [N m]), ``c`` = `rigid_constants`.  Eq. (1)'s
    forces with Euler's equation ``J omega' = tau - omega x J omega - drag`` (quadratic
    ``drag_rot`` and linear ``drag_rot_lin``, SIH's ``SIH_KDW``), quaternion kinematics
    ``q' = q (0, omega) / 2`` and first-order rotor lag.  All scalars: no trigonometry, and no
    array for numba to reference-count.
    """
    m, jx, jy, jz, l, kap, jr, inv_sqrt_kf, kx, ky, kz, kphi, kth, kpsi, kwx, kwy, kwz, g, \
        inv_tau = c
    t1, t2, t3, t4 = s[13], s[14], s[15], s[16]
    uz = t1 + t2 + t3 + t4
    u_phi = l * (-t1 + t2 + t3 - t4)
    u_theta = l * (t1 - t2 + t3 - t4)
    u_psi = kap * (-t1 - t2 + t3 + t4)
    # net rotor speed about body +z (Omega_bar)
    wb = inv_sqrt_kf * (math.sqrt(max(t1, 0.0)) + math.sqrt(max(t2, 0.0)) - math.sqrt(max(t3, 0.0))
               - math.sqrt(max(t4, 0.0)))
    vx, vy, vz = s[3], s[4], s[5]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    p, q, r = s[10], s[11], s[12]
    # body z axis in the world frame (third column of R)
    zx = 2.0 * (qx * qz + qw * qy)
    zy = 2.0 * (qy * qz - qw * qx)
    zz = qw * qw - qx * qx - qy * qy + qz * qz
    return (vx, vy, vz,
            (zx * uz - kx * vx + w[0]) / m,
            (zy * uz - ky * vy + w[1]) / m,
            (zz * uz - kz * vz + w[2]) / m - g,
            0.5 * (-qx * p - qy * q - qz * r),
            0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q + qz * p - qx * r),
            0.5 * (qw * r + qx * q - qy * p),
            ((jy - jz) * q * r - jr * q * wb - kphi * p * abs(p) - kwx * p + u_phi + w[3]) / jx,
            ((jz - jx) * p * r + jr * p * wb - kth * q * abs(q) - kwy * q + u_theta + w[4]) / jy,
            ((jx - jy) * p * q - kpsi * r * abs(r) - kwz * r + u_psi + w[5]) / jz,
            (cmd[0] - t1) * inv_tau, (cmd[1] - t2) * inv_tau, (cmd[2] - t3) * inv_tau,
            (cmd[3] - t4) * inv_tau)


@kernel(fastmath=_FASTMATH, inline="always")
def _axpy(s, h, d):
    """Return s + h d for 17-tuples (an RK4 stage's state)."""
    return (s[0] + h * d[0], s[1] + h * d[1], s[2] + h * d[2], s[3] + h * d[3],
            s[4] + h * d[4], s[5] + h * d[5], s[6] + h * d[6], s[7] + h * d[7],
            s[8] + h * d[8], s[9] + h * d[9], s[10] + h * d[10], s[11] + h * d[11],
            s[12] + h * d[12], s[13] + h * d[13], s[14] + h * d[14], s[15] + h * d[15],
            s[16] + h * d[16])


@kernel(fastmath=_FASTMATH, inline="always")
def _rk4_sum(a, b, c, d):
    """Return (a + 2 b + 2 c + d) / 6 for 17-tuples (RK4's mean slope)."""
    return ((a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]) / 6.0,
            (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1]) / 6.0,
            (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2]) / 6.0,
            (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3]) / 6.0,
            (a[4] + 2.0 * b[4] + 2.0 * c[4] + d[4]) / 6.0,
            (a[5] + 2.0 * b[5] + 2.0 * c[5] + d[5]) / 6.0,
            (a[6] + 2.0 * b[6] + 2.0 * c[6] + d[6]) / 6.0,
            (a[7] + 2.0 * b[7] + 2.0 * c[7] + d[7]) / 6.0,
            (a[8] + 2.0 * b[8] + 2.0 * c[8] + d[8]) / 6.0,
            (a[9] + 2.0 * b[9] + 2.0 * c[9] + d[9]) / 6.0,
            (a[10] + 2.0 * b[10] + 2.0 * c[10] + d[10]) / 6.0,
            (a[11] + 2.0 * b[11] + 2.0 * c[11] + d[11]) / 6.0,
            (a[12] + 2.0 * b[12] + 2.0 * c[12] + d[12]) / 6.0,
            (a[13] + 2.0 * b[13] + 2.0 * c[13] + d[13]) / 6.0,
            (a[14] + 2.0 * b[14] + 2.0 * c[14] + d[14]) / 6.0,
            (a[15] + 2.0 * b[15] + 2.0 * c[15] + d[15]) / 6.0,
            (a[16] + 2.0 * b[16] + 2.0 * c[16] + d[16]) / 6.0)


@kernel(fastmath=_FASTMATH, inline="always")
def rk4_rigid(s, cmd, w0, wh, w1, c, dt):
    """Return (state after one RK4 step of `rigid_deriv`, mean slope); wind at t, t+dt/2, t+dt."""
    d1 = rigid_deriv(s, cmd, w0, c)
    d2 = rigid_deriv(_axpy(s, 0.5 * dt, d1), cmd, wh, c)
    d3 = rigid_deriv(_axpy(s, 0.5 * dt, d2), cmd, wh, c)
    d4 = rigid_deriv(_axpy(s, dt, d3), cmd, w1, c)
    mean = _rk4_sum(d1, d2, d3, d4)
    return _axpy(s, dt, mean), mean


@kernel(fastmath=_FASTMATH, inline="always")
def unit_quat(qw, qx, qy, qz):
    """Return the quaternion scaled to unit norm."""
    nq = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw * nq, qx * nq, qy * nq, qz * nq


@kernel(fastmath=_FASTMATH, inline="always")
def euler_of(qw, qx, qy, qz, p, q, r):
    """Return Z-Y-X Euler angles and Euler rates of a unit quaternion and body rates.

    (phi, theta, psi, phi', theta', psi'): the row's attitude and rates.  The rates come from
    the rotation matrix (no sine or cosine); singular at theta = +-90 deg.
    """
    # rotation matrix entries: R[2,1] = sin(phi) cos(theta), R[2,2] = cos(phi) cos(theta)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    s_th = min(1.0, max(-1.0, 2.0 * (qw * qy - qx * qz)))
    c_th = math.sqrt(r21 * r21 + r22 * r22)
    sph, cph = r21 / c_th, r22 / c_th
    a = q * sph + r * cph
    return (math.atan2(r21, r22), math.asin(s_th),
            wrap_pi(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))),
            p + a * s_th / c_th, q * cph - r * sph, a / c_th)


@kernel(fastmath=_FASTMATH)
def _refresh_row(states, qmem, i) -> None:
    """Write vehicle ``i``'s Euler angles and rates into its row if the quaternion moved on.

    The kernel integrates the quaternion every step but derives the row's Euler angles (two
    atan2 and an asin, a tenth of the tick) only when something reads them: a PX4 controller
    cycle, a disarmed reset, ground contact, the end of the call.
    """
    if qmem[i, Q_STALE] == 0.0:
        return
    eu = euler_of(qmem[i, 0], qmem[i, 1], qmem[i, 2], qmem[i, 3], qmem[i, 4], qmem[i, 5],
                  qmem[i, 6])
    for j in range(6):
        states[i, 6 + j] = eu[j]
        qmem[i, 7 + j] = eu[j]
    qmem[i, Q_STALE] = 0.0


_WIND_CHUNK = 64        # physics steps per wind_samples call (its buffer: 2 x 64 + 1 rows)
# qmem row: unit quaternion (4), body rates (3), the Euler angles and rates last written to the
# row (6), 1 while the row's attitude is older than the quaternion
Q_STALE = 13
QMEM_WIDTH = 14
WORK_WIDTH = 6 * (2 * _WIND_CHUNK + 1)     # the kernels' scratch (>= the paper kernel's 118)


@kernel(fastmath=_FASTMATH)
def _fleet_kernel_px4(states, mem, setpoints, landed, accel, motor_cmd, motor_eff, par, pxp,
                      pxm, qmem, wind_kind, wind_par, wind_table, work, k0, dt, n_steps):
    """Step the fleet with the ``px4`` inner loop (``_fleet_kernel``'s counterpart).

    PX4 controller cycles run at their own rate; the rigid body is integrated by RK4 on body
    rates with a unit quaternion (`rigid_deriv`); the row keeps Euler angles and Euler rates in
    [6:12] for its readers, derived from the quaternion when read (`_refresh_row`).
    ``qmem[i]`` holds vehicle i's quaternion and body rates and the row's angles and rates as
    the kernel wrote them: a row written from outside (`Fleet.set_state`, the constructor,
    ground contact) differs from them, and the quaternion is rebuilt from the row.  The RK4
    works on tuples of scalars (registers, no stores between the stages).
    ``work``: scratch of at least ``WORK_WIDTH`` floats (the wind samples of a chunk).
    """
    n_veh = states.shape[0]
    wbuf = work[:6 * (2 * _WIND_CHUNK + 1)].reshape((2 * _WIND_CHUNK + 1, 6))
    c = rigid_constants(par)
    weight = par[P_MASS] * par[P_G]
    tmax = par[P_TMAX]
    tq_scale = (4.0 * 0.7071067811865476 * par[P_ARM] * tmax,
                4.0 * 0.7071067811865476 * par[P_ARM] * tmax, 4.0 * par[P_KAPPA] * tmax)
    for c0 in range(0, n_steps, _WIND_CHUNK):
        n_chunk = min(_WIND_CHUNK, n_steps - c0)
        wind_samples(wind_kind, wind_par, wind_table, (k0 + c0) * dt, 0.5 * dt,
                     wbuf[:2 * n_chunk + 1])
        for step in range(n_chunk):
            j0 = 2 * step
            w0 = (wbuf[j0, 0], wbuf[j0, 1], wbuf[j0, 2], wbuf[j0, 3], wbuf[j0, 4], wbuf[j0, 5])
            j0 += 1
            wh = (wbuf[j0, 0], wbuf[j0, 1], wbuf[j0, 2], wbuf[j0, 3], wbuf[j0, 4], wbuf[j0, 5])
            j0 += 1
            w1 = (wbuf[j0, 0], wbuf[j0, 1], wbuf[j0, 2], wbuf[j0, 3], wbuf[j0, 4], wbuf[j0, 5])
            for i in range(n_veh):
                written = False
                for j in range(6):
                    if states[i, 6 + j] != qmem[i, 7 + j]:
                        written = True
                if written:
                    q0, q1, q2, q3 = euler_to_quat(states[i, 6], states[i, 7], states[i, 8])
                    bp, bq, br = euler_rates_to_body(states[i, 6], states[i, 7], states[i, 9],
                                                     states[i, 10], states[i, 11])
                    qmem[i, 0], qmem[i, 1], qmem[i, 2], qmem[i, 3] = q0, q1, q2, q3
                    qmem[i, 4], qmem[i, 5], qmem[i, 6] = bp, bq, br
                    for j in range(6):
                        qmem[i, 7 + j] = states[i, 6 + j]
                    qmem[i, Q_STALE] = 0.0
                mode = int(setpoints[i, 0])
                if mode == MODE_DISARMED:
                    _refresh_row(states, qmem, i)
                    px4_reset(pxm[i], states[i], pxp[i])
                    cmd = (0.0, 0.0, 0.0, 0.0)
                else:
                    due, pxm[i, Y_ACC] = px4_cycle_due(pxm[i, Y_ACC], 1.0 / pxp[i, X_RATE_HZ], dt)
                    if due:
                        _refresh_row(states, qmem, i)
                        px4_update(i, mode, setpoints, states[i, 6], states[i, 7],
                                   states[i, 8], qmem[i, 4], qmem[i, 5], qmem[i, 6],
                                   landed[i] > 0.5, tmax, pxp, pxm)
                    cmd = (pxm[i, Y_CMD] * motor_eff[i, 0], pxm[i, Y_CMD + 1] * motor_eff[i, 1],
                           pxm[i, Y_CMD + 2] * motor_eff[i, 2],
                           pxm[i, Y_CMD + 3] * motor_eff[i, 3])
                for j in range(4):
                    motor_cmd[i, j] = cmd[j]
                # torque demand [N m] for the logs (normalised torque x full-authority scale)
                for j in range(3):
                    mem[i, 24 + j] = pxm[i, Y_TQ + j] * tq_scale[j]
                s = (states[i, 0], states[i, 1], states[i, 2], states[i, 3], states[i, 4],
                     states[i, 5], qmem[i, 0], qmem[i, 1], qmem[i, 2], qmem[i, 3], qmem[i, 4],
                     qmem[i, 5], qmem[i, 6], states[i, 12], states[i, 13], states[i, 14],
                     states[i, 15])
                s, slope = rk4_rigid(s, cmd, w0, wh, w1, c, dt)
                for j in range(6):
                    states[i, j] = s[j]
                for j in range(4):
                    states[i, 12 + j] = s[13 + j]
                qmem[i, 0], qmem[i, 1], qmem[i, 2], qmem[i, 3] = unit_quat(s[6], s[7], s[8],
                                                                           s[9])
                qmem[i, 4], qmem[i, 5], qmem[i, 6] = s[10], s[11], s[12]
                qmem[i, Q_STALE] = 1.0
                accel[i, 0] = slope[3]
                accel[i, 1] = slope[4]
                accel[i, 2] = slope[5]
                # ground contact: no sinking below z = 0; landed with net upward force <= 0
                # (velocity, roll, pitch and rates held at zero: no sliding, no tipping)
                if states[i, 2] > _LANDED_EPS_M:
                    landed[i] = 0.0
                    continue
                _refresh_row(states, qmem, i)
                uz = states[i, 12] + states[i, 13] + states[i, 14] + states[i, 15]
                f_up = uz * math.cos(states[i, 6]) * math.cos(states[i, 7]) + w1[2] - weight
                if f_up <= 0.0:
                    landed[i] = 1.0
                    states[i, 2] = 0.0
                    for j in (3, 4, 5, 6, 7, 9, 10, 11):
                        states[i, j] = 0.0
                    accel[i, 0] = 0.0
                    accel[i, 1] = 0.0
                    accel[i, 2] = 0.0
                else:
                    landed[i] = 0.0
                    if states[i, 2] < 0.0:
                        states[i, 2] = 0.0
                        if states[i, 5] < 0.0:
                            states[i, 5] = 0.0
    for i in range(n_veh):
        _refresh_row(states, qmem, i)


@kernel
def _set_setpoints_kernel(setpoints, thrust, euler, active, thrust_max):
    """Run `Fleet.set_setpoint` (ATTITUDE) for every ``active`` vehicle in one call.

    Its checks and its clamp are written as Python's ``min(max(thrust, 0), thrust_max)``
    evaluates them; returns -1, or the first vehicle whose setpoint is not finite (nothing
    written from it on).
    """
    for i in range(setpoints.shape[0]):
        if not active[i]:
            continue
        t = thrust[i]
        e0 = euler[i, 0]
        e1 = euler[i, 1]
        e2 = euler[i, 2]
        if not (math.isfinite(t) and math.isfinite(e0) and math.isfinite(e1)
                and math.isfinite(e2)):
            return i
        c = 0.0 if 0.0 > t else t
        if thrust_max < c:
            c = thrust_max
        row = setpoints[i]
        row[0] = MODE_ATTITUDE
        row[1] = c
        row[2] = e0
        row[3] = e1
        row[4] = e2
    return -1


AIRBORNE_RAMP_S = 2.0   # estimate errors fade in over this long after lift-off [s]
_NO_ESTIMATOR = (np.zeros((0, 9)), np.zeros((0, 9)), np.zeros((0, 9)), np.ones(9), np.zeros(9),
                 np.zeros(9), np.ones(2), np.zeros((0, 16)))


@kernel
def _update_estimates(states, landed, pxm, px4, z, ramp, x1, slow, fast_x, phi, q, q_f,
                      phi_sf, err, gain, est_rows):
    """Advance the estimate errors one step and write the estimated rows.

    The errors are scaled by each vehicle's airborne gain (ramped by ``ramp``); the ``px4``
    attitude controller gets the attitude part.
    """
    for i in range(states.shape[0]):
        if landed[i] > 0.5:
            gain[i] = max(0.0, gain[i] - ramp)
        else:
            gain[i] = min(1.0, gain[i] + ramp)
    advance_errors(z, x1, slow, fast_x, phi, q, q_f, phi_sf, err)
    for i in range(states.shape[0]):
        for k in range(states.shape[1]):
            est_rows[i, k] = states[i, k]
        for k in range(9):
            e = err[i, k] * gain[i]
            est_rows[i, k] += e
            if px4 and k >= 6:
                pxm[i, Y_EERR + k - 6] = e
        est_rows[i, 8] = wrap_pi(est_rows[i, 8])


@kernel
def fleet_step(px4, args_px4, args_paper, est, k0, dt, n_steps, z):
    """Advance the fleet ``n_steps`` physics steps, then its estimate (`Fleet.step`).

    ``args_*``: the kind's kernel arrays, ``est``: the estimator's (`Fleet.step_args`);
    ``z``: the estimator's deviates for this call (N, 18), unused when it is ideal.
    """
    if px4:
        _fleet_kernel_px4(*args_px4, k0, dt, n_steps)
    else:
        _fleet_kernel(*args_paper, k0, dt, n_steps)
    if est[0]:
        states = args_px4[0]
        _update_estimates(states, args_px4[3], args_px4[9], px4, z,
                          n_steps * dt / AIRBORNE_RAMP_S, *est[1:])


def _motor_efficiency(value, n: int) -> np.ndarray:
    if value is None:
        return np.ones((n, 4))
    eff = np.array(value, dtype=float)
    if eff.shape != (n, 4):
        raise ValueError(f"motor_efficiency: must have shape ({n}, 4), got {eff.shape}")
    if not (np.all(np.isfinite(eff)) and np.all(eff > 0.0) and np.all(eff <= 1.0)):
        raise ValueError(f"motor_efficiency: every value must be in (0, 1], got {eff.tolist()}")
    return eff


class Fleet:
    """N quadrotors with their simulated inner loops, wind, ground; stepped in one numba call.

    Parameters
    ----------
    params : QuadrotorParams
        Vehicle model (the same for every vehicle).
    wind : WindModel
        Disturbance model (spatially uniform).
    start_pos_enu_m : array (N, 3)
        Initial positions [m; ENU].  Vehicles start at rest, level, motors off, DISARMED.
    start_yaw_rad : array (N,)
        Initial yaw [rad; from East CCW].
    inner_loop : InnerLoopConfig, optional
        Inner-loop selection and gains (default: attitude AIFTSMC).
    physics_rate_hz : float
        RK4 and inner-loop rate (default 1000).
    estimator : EstimatorConfig, optional
        Estimate errors (``sim_bridge.autopilot.estimator``): with ``kind="ekf"`` the
        ``estimates`` rows carry PX4-EKF-like errors and the ``px4`` attitude controller
        controls on the estimated attitude.  Default: ideal (``estimates`` is the truth); the
        mission and the bridge turn it on for the ``px4`` inner loop.
    motor_efficiency : array (N, 4), optional
        Thrust each motor delivers per unit commanded, in (0, 1]: 0.8 is a rotor that lost
        20 % of its thrust (a chipped propeller, a weak motor).  The autopilot does not know;
        its integrators and allocation must absorb it.  Default: all 1.
    """

    def __init__(self, params: QuadrotorParams, wind: WindModel | None,
                 start_pos_enu_m: np.ndarray, start_yaw_rad: np.ndarray,
                 inner_loop: InnerLoopConfig | None = None,
                 physics_rate_hz: float = 1000.0,
                 estimator: EstimatorConfig | None = None,
                 motor_efficiency: np.ndarray | None = None) -> None:
        pos = np.atleast_2d(np.asarray(start_pos_enu_m, dtype=float))
        yaw = np.atleast_1d(np.asarray(start_yaw_rad, dtype=float))
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"start_pos_enu_m: must have shape (N, 3), got {pos.shape}")
        if yaw.shape != (pos.shape[0],):
            raise ValueError(f"start_yaw_rad: must have shape ({pos.shape[0]},), got {yaw.shape}")
        if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0.0):
            raise ValueError(f"physics_rate_hz: must be > 0 (got {physics_rate_hz})")
        self.params = params
        self.wind = wind if wind is not None else no_wind()
        self.inner_loop = inner_loop if inner_loop is not None else InnerLoopConfig()
        self.physics_rate_hz = float(physics_rate_hz)
        self.dt_s = 1.0 / self.physics_rate_hz
        self.n_vehicles = pos.shape[0]
        self._par = params.to_array()
        self._cfg = self.inner_loop.to_array(params)
        self._wind_kind = int(self.wind.kind_code)
        self._wind_par = np.ascontiguousarray(self.wind.params, dtype=np.float64)
        table = getattr(self.wind, "table", None)
        self._wind_table = np.ascontiguousarray(np.zeros((0, 6)) if table is None else table,
                                                dtype=np.float64)
        n = self.n_vehicles
        self._states = np.zeros((n, STATE_WIDTH))
        self._states[:, 0:3] = pos
        self._states[:, 8] = [wrap_pi(float(a)) for a in yaw]
        self._mem = np.zeros((n, MEM_WIDTH))
        for i in range(n):
            reset_memory(self._mem[i], self._states[i], self._cfg)
        self._setpoints = np.zeros((n, SP_WIDTH))
        self._landed = (pos[:, 2] <= _LANDED_EPS_M).astype(float)
        self._accel = np.zeros((n, 3))
        self._motor_cmd = np.zeros((n, 4))
        self._motor_eff = _motor_efficiency(motor_efficiency, n)
        self._k = 0
        self._thrust_max_n = 4.0 * params.max_thrust_per_motor_n
        self._states_ro = self._states.view()
        self._states_ro.flags.writeable = False
        # PX4 inner loop: per-vehicle PX4 parameters (PARAM_SET-able) and controller memory
        self._px4 = int(self._cfg[0]) == KIND_PX4
        self._pxp = np.tile(default_px4_param_array(), (n, 1))
        self._pxm = np.zeros((n, N_PXM))
        for i in range(n):
            px4_reset(self._pxm[i], self._states[i], self._pxp[i])
        # the px4 plant's quaternion and body rates; NaN: rebuilt from the row on the first step
        self._qmem = np.full((n, QMEM_WIDTH), np.nan)
        self._work = np.zeros(WORK_WIDTH)
        # estimate errors: scaled by an airborne gain (0 on the ground, where SIH adds no IMU
        # noise with the motors off, ramping to 1 over AIRBORNE_RAMP_S after lift-off)
        self.estimator = estimator if estimator is not None else EstimatorConfig(kind="ideal")
        self._est = EstimateErrors(n, self.estimator) if self.estimator.enabled else None
        self._est_gain = np.zeros(n)
        self._est_rows = self._states.copy()
        self._est_ro = self._est_rows.view()
        self._est_ro.flags.writeable = False
        self._kernel_args: Any = None     # bound on the first step (step_args)

    # --- time and state -------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulation time [s] (step count times dt, so it does not drift)."""
        return self._k * self.dt_s

    @property
    def step_count(self) -> int:
        """Physics steps taken since the start."""
        return self._k

    @property
    def states(self) -> np.ndarray:
        """(N, 16) live packed rows (read-only view; layout in ``state.py``)."""
        return self._states_ro

    @property
    def estimates(self) -> np.ndarray:
        """Return the (N, 16) rows as the autopilot's estimator reports them (read-only).

        They are the plant rows plus the estimate errors (pos, vel, Euler angles), or ``states``
        itself when ideal.
        """
        if self._est is None:
            return self._states_ro
        return self._est_ro

    def _estimator_arrays(self) -> tuple:
        est = self._est
        arrays = est.kernel_arrays() if est is not None else _NO_ESTIMATOR
        return (est is not None, *arrays, self._est_gain, self._est_rows)

    def state(self, i: int) -> VehicleState:
        """Snapshot of vehicle ``i``."""
        return unpack(self._states[i], self.t_s, self._landed[i] > 0.5)

    def set_state(self, i: int, state: VehicleState) -> None:
        """Overwrite vehicle ``i``'s plant state (tests, resets); controller memory is reset."""
        self._states[i] = pack(state)
        self._states[i, 8] = wrap_pi(float(self._states[i, 8]))
        self._landed[i] = 1.0 if (state.landed and state.pos_enu_m[2] <= _LANDED_EPS_M) else 0.0
        reset_memory(self._mem[i], self._states[i], self._cfg)
        self._mem[i, 27] = -1.0
        px4_reset(self._pxm[i], self._states[i], self._pxp[i])
        self._est_rows[i] = self._states[i]

    def set_px4_params(self, i: int, get) -> None:
        """Set vehicle ``i``'s PX4 parameters for the ``px4`` inner loop.

        ``get(name)`` returns a value (``ParamStore.f``, ``dict.__getitem__``).  Takes effect at
        the next controller cycle (filter states are kept, as PX4 keeps them across a parameter
        change).
        """
        rate = float(self._pxp[i, X_RATE_HZ])
        self._pxp[i] = px4_param_array(get, rate)

    def px4_params(self, i: int) -> np.ndarray:
        """Vehicle ``i``'s packed PX4 parameter row (copy; layout ``px4_control.X_*``)."""
        return self._pxp[i].copy()

    def landed(self, i: int) -> bool:
        """Vehicle ``i`` is on the ground with thrust below weight."""
        return bool(self._landed[i] > 0.5)

    # --- commands ---------------------------------------------------------------------------
    def set_setpoint(self, i: int, thrust_n: float, euler_d_rad: np.ndarray,
                     mode: SetpointMode | int = ATTITUDE) -> None:
        """Hold a setpoint for vehicle ``i`` until replaced (zero-order hold).

        ATTITUDE: collective thrust [N] + Euler angles [rad] (what PX4 gets from
        SET_ATTITUDE_TARGET).  RATES: collective thrust + Euler-rate setpoint [rad/s] in
        ``euler_d_rad``.  DISARMED: motors commanded to 0 (arguments ignored).
        """
        m = int(mode)
        if m not in _MODES:
            raise ValueError(f"mode: must be one of {sorted(_MODES)} (got {mode!r})")
        e0, e1, e2 = (float(v) for v in euler_d_rad)
        thrust = float(thrust_n)
        if not (math.isfinite(thrust) and math.isfinite(e0) and math.isfinite(e1)
                and math.isfinite(e2)):
            raise ValueError(f"setpoint: thrust and euler_d_rad must be finite "
                             f"(got {thrust_n!r}, {euler_d_rad!r})")
        row = self._setpoints[i]
        row[0] = m
        row[1] = min(max(thrust, 0.0), self._thrust_max_n)
        row[2] = e0
        row[3] = e1
        row[4] = e2

    def set_attitude_setpoints(self, thrust_n: np.ndarray, euler_d_rad: np.ndarray,
                               active: np.ndarray) -> None:
        """Set ATTITUDE setpoints for every vehicle with ``active[i]`` in one compiled call.

        ``active`` bool (N,), ``thrust_n`` (N,) [N], ``euler_d_rad`` (N, 3) [rad]: the
        in-process sim's per-tick path; same checks, same clamp, same rows as `set_setpoint`.
        """
        bad = _set_setpoints_kernel(self._setpoints, thrust_n, euler_d_rad, active,
                                    self._thrust_max_n)
        if bad >= 0:
            raise ValueError(f"setpoint: thrust and euler_d_rad must be finite (vehicle {bad}: "
                             f"got {thrust_n[bad]!r}, {euler_d_rad[bad]!r})")

    def disarm(self, i: int) -> None:
        """Shorthand for a DISARMED setpoint."""
        self.set_setpoint(i, 0.0, np.zeros(3), DISARMED)

    # --- stepping ---------------------------------------------------------------------------
    def step(self, n_steps: int = 1) -> None:
        """Advance all vehicles ``n_steps`` physics steps (one numba call)."""
        n = int(n_steps)
        if n < 0:
            raise ValueError(f"n_steps: must be >= 0 (got {n_steps})")
        if n == 0:
            return
        px4, args_px4, args_paper, est = self.step_args()
        z = self.draw_deviates(1, n)[0]
        fleet_step(px4, args_px4, args_paper, est, self._k, self.dt_s, n, z)
        self._k += n

    def step_args(self) -> Any:
        """Return the arrays `fleet_step` works on, bound once (changed only in place).

        A compiled caller (`companion sim`'s loop) passes them to `fleet_step` itself, with
        the step count and the estimator's deviates (`draw_deviates`), then reports the steps
        with `count_steps`.  The per-call argument lookups were a tenth of its tick.
        """
        args = self._kernel_args
        if args is None:
            args = self._kernel_args = (
                self._px4,
                (self._states, self._mem, self._setpoints, self._landed, self._accel,
                 self._motor_cmd, self._motor_eff, self._par, self._pxp, self._pxm,
                 self._qmem, self._wind_kind, self._wind_par, self._wind_table, self._work),
                (self._states, self._mem, self._setpoints, self._landed, self._accel,
                 self._motor_cmd, self._motor_eff, self._par, self._cfg, self._wind_kind,
                 self._wind_par, self._wind_table, self._work),
                self._estimator_arrays())
        return args

    def wind_arrays(self) -> tuple:
        """Return the wind as the plant evaluates it (`wind_eval`'s kind, parameters, table)."""
        return (self._wind_kind, self._wind_par, self._wind_table)

    @property
    def thrust_max_n(self) -> float:
        """Largest collective thrust a setpoint may ask for [N] (4 motors at full thrust)."""
        return self._thrust_max_n

    def draw_deviates(self, n_calls: int, n_steps: int) -> np.ndarray:
        """Draw the estimator's deviates for ``n_calls`` `fleet_step` calls of ``n_steps`` each.

        (n_calls, N, 18); an empty (n_calls, 0, 18) when the estimate is ideal.
        """
        if self._est is None:
            return np.zeros((int(n_calls), 0, 18))
        self._est.prepare(int(n_steps) * self.dt_s)
        return self._est.draw(int(n_calls))

    def count_steps(self, n_steps: int) -> None:
        """Advance the step count after a compiled caller ran `fleet_step` ``n_steps`` times."""
        self._k += int(n_steps)

    # --- telemetry --------------------------------------------------------------------------
    def accel_enu_m_s2(self, i: int) -> np.ndarray:
        """Return vehicle ``i``'s specific force over the last step [m/s^2; ENU].

        It is the kinematic acceleration minus gravity (what an accelerometer measures, ~ +g up
        in hover).
        """
        a = self._accel[i].copy()
        a[2] += self.params.gravity_m_s2
        return a

    def kinematic_accel_enu_m_s2(self, i: int) -> np.ndarray:
        """Kinematic acceleration dv/dt of vehicle ``i`` over the last step [m/s^2; ENU]."""
        return self._accel[i].copy()

    def motor_command_n(self, i: int) -> np.ndarray:
        """Last motor thrust commands of vehicle ``i`` after allocation/saturation [N]."""
        return self._motor_cmd[i].copy()

    def inner_loop_diagnostics(self, i: int) -> dict[str, np.ndarray]:
        """Return the attitude-loop internals of vehicle ``i``.

        They are the sliding surface, adaptive gains, filtered desired angles/rates and the
        torque demand before allocation.
        """
        m = self._mem[i]
        if self._px4:
            x = self._pxm[i]
            return {"body_rate_sp_rad_s": x[Y_RSP:Y_RSP + 3].copy(),
                    "torque_norm": x[Y_TQ:Y_TQ + 3].copy(),
                    "torque_demand_n_m": m[24:27].copy()}
        return {"s_att": m[21:24].copy(), "k1_hat": m[9:12].copy(), "k2_hat": m[12:15].copy(),
                "euler_d_filt_rad": m[0:3].copy(), "euler_rate_d_filt_rad_s": m[3:6].copy(),
                "torque_demand_n_m": m[24:27].copy()}

    def attitude_internals(self) -> tuple[np.ndarray, np.ndarray]:
        """Return all vehicles' torque demand and attitude sliding surfaces as read-only views.

        The torque demand is before allocation (N, 3) [N m; body FLU], the surfaces (N, 3); views
        let the log read them each tick without copies.
        """
        torque = self._mem[:, 24:27].view()
        surface = self._mem[:, 21:24].view()
        torque.flags.writeable = False
        surface.flags.writeable = False
        return torque, surface

    def wind_force_torque(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """d_ext at ``t_s``: (force_enu_n (3,), torque_body_n_m (3,)) (for logs)."""
        return self.wind.force_torque(t_s, None)


def bench_fleet(n_vehicles: int = 3, sim_seconds: float = 20.0, repeats: int = 5,
                inner_loop: InnerLoopConfig | None = None, verbose: bool = True) -> float:
    """Measure the median vehicle-physics-steps per second of ``Fleet.step``; print, return it.

    The vehicles hover under the paper's wind; the compile is excluded.
    """
    from sim_bridge.dynamics.wind import paper_wind

    params = QuadrotorParams()
    rates = []
    n_steps = int(round(sim_seconds * 1000.0))
    for _ in range(repeats + 1):
        pos = np.zeros((n_vehicles, 3))
        pos[:, 0] = np.arange(n_vehicles) * 2.0
        pos[:, 2] = 5.0
        fleet = Fleet(params, paper_wind(), pos, np.zeros(n_vehicles), inner_loop)
        for i in range(n_vehicles):
            st = fleet.state(i)
            fleet.set_state(i, VehicleState(0.0, st.pos_enu_m, st.vel_enu_m_s, st.euler_rad,
                                            st.euler_rate_rad_s,
                                            np.full(4, params.hover_thrust_per_motor_n)))
            fleet.set_setpoint(i, params.mass_kg * params.gravity_m_s2, np.zeros(3))
        t0 = time.perf_counter()
        fleet.step(n_steps)
        rates.append(n_vehicles * n_steps / (time.perf_counter() - t0))
    med = float(np.median(rates[1:]))   # the first run includes JIT load/compile
    if verbose:
        print(f"Fleet.step: {n_vehicles} vehicles, {sim_seconds:g} s at 1 kHz, median of "
              f"{repeats}: {med:,.0f} vehicle-steps/s "
              f"({med / n_vehicles / 1000.0:,.0f}x real time)")
    return med
