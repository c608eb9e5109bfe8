"""PX4-faithful inner loop (inner-loop kind ``px4``), as numba kernels.

It is mc_att_control + mc_rate_control + control allocation, with the gains read from the
vehicle's PX4 parameters.

Behaviour emulated (PX4 ``main`` 2026-03, written from its documented/observed behaviour):

* **Sensor path** (``VehicleAngularVelocity``): the body rate is low-passed by a 2nd-order
  Butterworth biquad at ``IMU_GYRO_CUTOFF``; the D term uses the sample-to-sample derivative
  of that filtered rate, low-passed by a second biquad at ``IMU_DGYRO_CUTOFF``.
* **Attitude controller** (``AttitudeControl``): quaternion law.  The reduced attitude (the
  shortest rotation that puts the current thrust axis on the desired one, applied in the world
  frame) is tracked first; the remaining yaw rotation is blended in with ``MC_YAW_WEIGHT``
  and the yaw gain is divided by that weight; the error ``2 sign(qe_w) qe_xyz`` times
  ``MC_*_P`` is the body-rate setpoint, clamped to ``MC_*RATE_MAX``.  No yaw-rate feed-forward
  (offboard attitude setpoints carry none).
* **Rate controller** (``RateControl``): ``K (P e + I int - D d(omega_f)/dt) + FF sp`` with
  ``MC_*RATE_K`` multiplying P, I and D; the integrator runs after the output, only while
  not landed, with PX4's error-dependent I factor ``max(0, 1 - (e / 400 deg/s)^2)``, clamped
  to ``MC_*_INT_LIM``, and stops integrating in the direction in which the allocation
  reported saturation on the previous cycle (anti-windup).  The yaw torque is low-passed
  first order at ``MC_YAW_TQ_CUTOFF``.
* **Control allocation** (``ControlAllocationSequentialDesaturation`` on a symmetric quad X):
  normalised mix (roll/pitch +-1/sqrt(2) per motor, yaw +-1, collective 1), airmode off:
  thrust may only be lowered to unsaturate, then roll, then pitch are scaled, then yaw is
  added and desaturated against a 15 % raised upper limit, then thrust is lowered again;
  clip to [0, 1].  ``MC_AIRMODE`` 1 / 2 follow PX4's roll-pitch / roll-pitch-yaw variants.
  The unallocated torque gives the saturation flags for the anti-windup.
* **Thrust model**: actuator ``u`` in [0, 1] commands rotor thrust ``u * T_max`` (SIH: linear,
  ``THR_MDL_FAC`` 0); the rotor lag ``SIH_T_TAU`` is the plant's motor time constant.

All controller stages run at ``rate_hz`` (250 Hz: SIH's IMU / ``IMU_INTEG_RATE``, at which
PX4's attitude and rate controllers run in SIH); the motor commands are held between updates.
The frames are the plant's (body FLU, world ENU): the quaternion law is frame-covariant and
PX4's gains are the same on the mirrored axes, so this is PX4's law expressed in FLU.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numba import njit

_FASTMATH = {"contract", "nsz", "arcp", "reassoc", "afn"}
_DEG = math.pi / 180.0
_SQRT1_2 = math.sqrt(0.5)

# --- packed PX4 parameter vector (one row per vehicle) ------------------------------------------
X_ATT_P = 0        # (3) MC_ROLL_P, MC_PITCH_P, MC_YAW_P
X_YAW_W = 3        # MC_YAW_WEIGHT
X_RMAX = 4         # (3) MC_*RATE_MAX [rad/s]
X_RP = 7           # (3) K * MC_*RATE_P
X_RI = 10          # (3) K * MC_*RATE_I
X_RD = 13          # (3) K * MC_*RATE_D
X_RFF = 16         # (3) MC_*RATE_FF
X_ILIM = 19        # (3) MC_RR/PR/YR_INT_LIM
X_GYRO_FC = 22     # IMU_GYRO_CUTOFF [Hz]
X_DGYRO_FC = 23    # IMU_DGYRO_CUTOFF [Hz]
X_YAW_TQ_FC = 24   # MC_YAW_TQ_CUTOFF [Hz]
X_RATE_HZ = 25     # controller rate [Hz]
X_AIRMODE = 26     # MC_AIRMODE
N_PX = 28

# --- memory row ------------------------------------------------------------------------------
Y_GF = 0           # (6) gyro biquad delay elements, 2 per axis
Y_DF = 6           # (6) D-term biquad delay elements
Y_WPREV = 12       # (3) previous filtered rate
Y_INT = 15         # (3) rate integrators
Y_YTQ = 18         # yaw torque low-pass state
Y_SATP = 19        # (3) allocation saturated in + direction (1/0)
Y_SATN = 22        # (3) allocation saturated in - direction
Y_CMD = 25         # (4) held motor thrust commands [N]
Y_ACC = 29         # time since the last controller update [s]
Y_RSP = 30         # (3) last body-rate setpoint [rad/s; FLU]
Y_TQ = 33          # (3) last normalised torque setpoint
Y_MODE = 36        # mode at the last update (-1: fresh)
Y_WF = 37          # (3) last filtered rate
Y_AF = 40          # (3) last filtered angular acceleration
Y_EERR = 44        # (3) estimate error (roll, pitch, yaw) [rad] added to the attitude the
                   # controller sees (sim_bridge.autopilot.estimator); kept by px4_reset
N_PXM = 47

PX4_RATE_HZ = 250.0

_AXES = ("ROLL", "PITCH", "YAW")
_RATE = ("ROLLRATE", "PITCHRATE", "YAWRATE")
_ILIM = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")


def px4_param_array(get: Callable[[str], float], rate_hz: float = PX4_RATE_HZ) -> np.ndarray:
    """Pack the PX4 parameters the ``px4`` inner loop uses.

    ``get(name)`` returns a value (e.g. ``ParamStore.f``).
    """
    a = np.zeros(N_PX)
    for k in range(3):
        a[X_ATT_P + k] = float(get(f"MC_{_AXES[k]}_P"))
        a[X_RMAX + k] = float(get(f"MC_{_RATE[k]}_MAX")) * _DEG
        kk = float(get(f"MC_{_RATE[k]}_K"))
        a[X_RP + k] = kk * float(get(f"MC_{_RATE[k]}_P"))
        a[X_RI + k] = kk * float(get(f"MC_{_RATE[k]}_I"))
        a[X_RD + k] = kk * float(get(f"MC_{_RATE[k]}_D"))
        a[X_RFF + k] = float(get(f"MC_{_RATE[k]}_FF"))
        a[X_ILIM + k] = float(get(_ILIM[k]))
    a[X_YAW_W] = min(max(float(get("MC_YAW_WEIGHT")), 0.0), 1.0)
    a[X_GYRO_FC] = float(get("IMU_GYRO_CUTOFF"))
    a[X_DGYRO_FC] = float(get("IMU_DGYRO_CUTOFF"))
    a[X_YAW_TQ_FC] = float(get("MC_YAW_TQ_CUTOFF"))
    a[X_RATE_HZ] = float(rate_hz)
    a[X_AIRMODE] = float(int(get("MC_AIRMODE")))
    return a


def default_px4_param_array() -> np.ndarray:
    """``px4_param_array`` of the SITL defaults (the served parameter table)."""
    from sim_bridge.autopilot.params import ParamStore

    return px4_param_array(ParamStore().f)


# --- small helpers ---------------------------------------------------------------------------

@njit(cache=True, fastmath=_FASTMATH)
def biquad_coeffs(fs: float, fc: float):
    """Return the 2nd-order Butterworth low-pass (bilinear, pre-warped): (b0, b1, b2, a1, a2).

    (1, 0, 0, 0, 0) = pass-through when fc <= 0 or fc >= fs/2.
    """
    if fc <= 0.0 or fc >= 0.5 * fs:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    ohm = math.tan(math.pi * fc / fs)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = 2.0 * (ohm * ohm - 1.0) / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
    return b0, 2.0 * b0, b0, a1, a2


@njit(cache=True, fastmath=_FASTMATH)
def biquad_step(mem: np.ndarray, j: int, x: float, b0: float, b1: float, b2: float,
                a1: float, a2: float) -> float:
    """Direct form II; delay elements mem[j], mem[j+1]."""
    d1 = mem[j]
    d2 = mem[j + 1]
    d0 = x - d1 * a1 - d2 * a2
    mem[j + 1] = d1
    mem[j] = d0
    return b0 * d0 + b1 * d1 + b2 * d2


@njit(cache=True, fastmath=_FASTMATH)
def biquad_reset(mem: np.ndarray, j: int, value: float, a1: float, a2: float) -> None:
    """Delay elements of the steady state at ``value`` (unit DC gain)."""
    d = value / (1.0 + a1 + a2)
    mem[j] = d
    mem[j + 1] = d


@njit(cache=True, fastmath=_FASTMATH)
def euler_to_quat(phi: float, theta: float, psi: float):
    """Hamilton (w, x, y, z) of R = Rz(psi) Ry(theta) Rx(phi) (body -> world)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@njit(cache=True, fastmath=_FASTMATH)
def qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Return the Hamilton product a * b of two quaternions given as (w, x, y, z) scalars."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(cache=True, fastmath=_FASTMATH)
def _qnorm(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@njit(cache=True, fastmath=_FASTMATH)
def _dcm_z(w, x, y, z):
    """Third column of the rotation matrix (body z axis in the world frame)."""
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z


@njit(cache=True, fastmath=_FASTMATH)
def euler_rates_to_body(phi: float, theta: float, dphi: float, dtheta: float, dpsi: float):
    """Body rates (p, q, r) of Z-Y-X Euler rates."""
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return dphi - st * dpsi, cp * dtheta + sp * ct * dpsi, -sp * dtheta + cp * ct * dpsi


@njit(cache=True, fastmath=_FASTMATH)
def body_to_euler_rates(phi: float, theta: float, p: float, q: float, r: float):
    """Z-Y-X Euler rates of body rates (singular at theta = +-90 deg)."""
    sp, cp = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    tt = math.sin(theta) / ct
    a = q * sp + r * cp
    return p + a * tt, q * cp - r * sp, a / ct


@njit(cache=True, fastmath=_FASTMATH)
def attitude_rate_setpoint(q0, q1, q2, q3, d0, d1, d2, d3, pxp: np.ndarray,
                           out: np.ndarray) -> None:
    """Run PX4 AttitudeControl::update: write the clamped body-rate setpoint to ``out``.

    From the current q and desired qd (body -> world).
    """
    yaw_w = pxp[X_YAW_W]
    ez0, ez1, ez2 = _dcm_z(q0, q1, q2, q3)
    dz0, dz1, dz2 = _dcm_z(d0, d1, d2, d3)
    # shortest rotation taking e_z to e_z_d (world frame)
    c0 = ez1 * dz2 - ez2 * dz1
    c1 = ez2 * dz0 - ez0 * dz2
    c2 = ez0 * dz1 - ez1 * dz0
    dt = ez0 * dz0 + ez1 * dz1 + ez2 * dz2
    rw = dt + math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + dt * dt)
    if rw < 1e-9:
        r0, r1, r2, r3 = d0, d1, d2, d3           # opposite thrust axes: full attitude
    else:
        a0, a1, a2, a3 = _qnorm(rw, c0, c1, c2)
        if abs(a1) > 1.0 - 1e-5 or abs(a2) > 1.0 - 1e-5:
            r0, r1, r2, r3 = d0, d1, d2, d3
        else:
            r0, r1, r2, r3 = qmul(a0, a1, a2, a3, q0, q1, q2, q3)
    # mix the full and the reduced desired attitude: q_mix = qd_red^-1 * qd
    m0, m1, m2, m3 = qmul(r0, -r1, -r2, -r3, d0, d1, d2, d3)
    if m0 < 0.0:
        m0, m1, m2, m3 = -m0, -m1, -m2, -m3
    m0 = min(max(m0, -1.0), 1.0)
    m3 = min(max(m3, -1.0), 1.0)
    y0 = math.cos(yaw_w * math.acos(m0))
    y3 = math.sin(yaw_w * math.asin(m3))
    e0, e1, e2, e3 = qmul(r0, r1, r2, r3, y0, 0.0, 0.0, y3)
    # error quaternion qe = q^-1 * qd, canonical
    f0, f1, f2, f3 = qmul(q0, -q1, -q2, -q3, e0, e1, e2, e3)
    s = 2.0 if f0 >= 0.0 else -2.0
    err0, err1, err2 = s * f1, s * f2, s * f3
    for k in range(3):
        g = pxp[X_ATT_P + k]
        if k == 2 and yaw_w > 1e-4:
            g = g / yaw_w
        e = err0 if k == 0 else (err1 if k == 1 else err2)
        v = g * e
        lim = pxp[X_RMAX + k]
        out[k] = min(max(v, -lim), lim)


@njit(cache=True, fastmath=_FASTMATH)
def _desat_gain(u: np.ndarray, vec: np.ndarray, umin: float, umax: float) -> float:
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        v = vec[i]
        if abs(v) < 1e-7:
            continue
        if u[i] < umin:
            k = (umin - u[i]) / v
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if u[i] > umax:
            k = (umax - u[i]) / v
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


@njit(cache=True, fastmath=_FASTMATH)
def _desaturate(u: np.ndarray, vec: np.ndarray, umin: float, umax: float,
                increase_only: bool) -> None:
    g = _desat_gain(u, vec, umin, umax)
    if increase_only and g < 0.0:
        return
    for i in range(4):
        u[i] += g * vec[i]
    g = 0.5 * _desat_gain(u, vec, umin, umax)
    for i in range(4):
        u[i] += g * vec[i]


# Motor order and torque signs of the plant (eq. (2)): roll = l(-T1+T2+T3-T4),
# pitch = l(T1-T2+T3-T4), yaw = kappa(-T1-T2+T3+T4) (body FLU).
_SR = (-1.0, 1.0, 1.0, -1.0)
_SP = (1.0, -1.0, 1.0, -1.0)
_SY = (-1.0, -1.0, 1.0, 1.0)


@njit(cache=True, fastmath=_FASTMATH)
def allocate_px4(thrust: float, tq: np.ndarray, airmode: int, u: np.ndarray,
                 work: np.ndarray, unalloc: np.ndarray) -> None:
    """Allocate normalised collective ``thrust`` and torque ``tq`` (3) to actuators ``u`` (4).

    ``u`` is in [0, 1]; ``unalloc`` (3) = demanded minus achieved normalised torque.  ``work``
    >= 16.
    """
    vr = work[0:4]
    vp = work[4:8]
    vy = work[8:12]
    vt = work[12:16]
    for i in range(4):
        vr[i] = _SQRT1_2 * _SR[i]
        vp[i] = _SQRT1_2 * _SP[i]
        vy[i] = _SY[i]
        vt[i] = -1.0                      # d u / d thrust_z (thrust_z = -collective)
    if airmode == 2:
        for i in range(4):
            u[i] = thrust + vr[i] * tq[0] + vp[i] * tq[1] + vy[i] * tq[2]
        _desaturate(u, vt, 0.0, 1.0, False)
        _desaturate(u, vy, 0.0, 1.0, False)
    else:
        for i in range(4):
            u[i] = thrust + vr[i] * tq[0] + vp[i] * tq[1]
        if airmode == 1:
            _desaturate(u, vt, 0.0, 1.0, False)
        else:
            _desaturate(u, vt, 0.0, 1.0, True)     # only reduce thrust
            _desaturate(u, vr, 0.0, 1.0, False)
            _desaturate(u, vp, 0.0, 1.0, False)
        # yaw: added, desaturated against a 15 % raised upper limit, then thrust reduced
        for i in range(4):
            u[i] += vy[i] * tq[2]
        _desaturate(u, vy, 0.0, 1.15, False)
        _desaturate(u, vt, 0.0, 1.0, True)
    for i in range(4):
        u[i] = min(max(u[i], 0.0), 1.0)
    ar = 0.0
    ap = 0.0
    ay = 0.0
    for i in range(4):
        ar += vr[i] * u[i]
        ap += vp[i] * u[i]
        ay += vy[i] * u[i]
    unalloc[0] = tq[0] - 0.5 * ar
    unalloc[1] = tq[1] - 0.5 * ap
    unalloc[2] = tq[2] - 0.25 * ay


@njit(cache=True, fastmath=_FASTMATH)
def px4_reset(pxm: np.ndarray, x: np.ndarray, pxp: np.ndarray) -> None:
    """Memory of a vehicle at rest in plant state ``x`` (filters at the current rate)."""
    for j in range(Y_EERR):
        pxm[j] = 0.0
    fs = pxp[X_RATE_HZ]
    _, _, _, a1, a2 = biquad_coeffs(fs, pxp[X_GYRO_FC])
    _, _, _, c1, c2 = biquad_coeffs(fs, pxp[X_DGYRO_FC])
    w0, w1, w2 = euler_rates_to_body(x[6], x[7], x[9], x[10], x[11])
    for k in range(3):
        w = w0 if k == 0 else (w1 if k == 1 else w2)
        biquad_reset(pxm, Y_GF + 2 * k, w, a1, a2)
        biquad_reset(pxm, Y_DF + 2 * k, 0.0, c1, c2)
        pxm[Y_WPREV + k] = w
        pxm[Y_WF + k] = w
    pxm[Y_ACC] = 1.0 / fs           # the first step updates at once
    pxm[Y_MODE] = -1.0


@njit(cache=True, fastmath=_FASTMATH)
def px4_update(mode: int, sp: np.ndarray, x: np.ndarray, landed: bool, tmax: float,
               pxp: np.ndarray, pxm: np.ndarray, scratch: np.ndarray) -> None:
    """Run one controller cycle (1 / X_RATE_HZ): set the held motor commands [N].

    Plant row ``x`` (Euler rates in [9:12]), setpoint row ``[mode, thrust_n, a0, a1, a2]``
    (Euler angles for ATTITUDE, body rates FLU for RATES) -> held motor commands
    ``pxm[Y_CMD:Y_CMD+4]`` [N].  ``scratch`` >= 32.
    """
    fs = pxp[X_RATE_HZ]
    dt = 1.0 / fs
    gb0, gb1, gb2, ga1, ga2 = biquad_coeffs(fs, pxp[X_GYRO_FC])
    db0, db1, db2, da1, da2 = biquad_coeffs(fs, pxp[X_DGYRO_FC])
    rsp = scratch[0:3]
    tq = scratch[3:6]
    u = scratch[6:10]
    unal = scratch[10:13]
    work = scratch[16:32]
    w0, w1, w2 = euler_rates_to_body(x[6], x[7], x[9], x[10], x[11])
    for k in range(3):
        w = w0 if k == 0 else (w1 if k == 1 else w2)
        wf = biquad_step(pxm, Y_GF + 2 * k, w, gb0, gb1, gb2, ga1, ga2)
        acc = (wf - pxm[Y_WPREV + k]) * fs
        pxm[Y_WPREV + k] = wf
        af = biquad_step(pxm, Y_DF + 2 * k, acc, db0, db1, db2, da1, da2)
        pxm[Y_WF + k] = wf
        pxm[Y_AF + k] = af
    if mode == 1:      # MODE_ATTITUDE
        # PX4 controls on its EKF estimate: the true attitude plus the estimate error
        q0, q1, q2, q3 = euler_to_quat(x[6] + pxm[Y_EERR], x[7] + pxm[Y_EERR + 1],
                                       x[8] + pxm[Y_EERR + 2])
        d0, d1, d2, d3 = euler_to_quat(sp[2], sp[3], sp[4])
        attitude_rate_setpoint(q0, q1, q2, q3, d0, d1, d2, d3, pxp, rsp)
    else:              # MODE_RATES: body rates as sent
        for k in range(3):
            rsp[k] = sp[2 + k]
    # rate controller
    for k in range(3):
        e = rsp[k] - pxm[Y_WF + k]
        tq[k] = (pxp[X_RP + k] * e + pxm[Y_INT + k] - pxp[X_RD + k] * pxm[Y_AF + k]
                 + pxp[X_RFF + k] * rsp[k])
        if not landed:
            if pxm[Y_SATP + k] > 0.5:
                e = min(e, 0.0)
            if pxm[Y_SATN + k] > 0.5:
                e = max(e, 0.0)
            f = e / (400.0 * _DEG)
            f = max(0.0, 1.0 - f * f)
            i_new = pxm[Y_INT + k] + f * pxp[X_RI + k] * e * dt
            lim = pxp[X_ILIM + k]
            if math.isfinite(i_new):
                pxm[Y_INT + k] = min(max(i_new, -lim), lim)
    fc = pxp[X_YAW_TQ_FC]
    if fc > 0.0:
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * fc))
        pxm[Y_YTQ] += alpha * (tq[2] - pxm[Y_YTQ])
        tq[2] = pxm[Y_YTQ]
    thrust = sp[1] / (4.0 * tmax)
    thrust = min(max(thrust, 0.0), 1.0)
    allocate_px4(thrust, tq, int(pxp[X_AIRMODE]), u, work, unal)
    for k in range(3):
        pxm[Y_SATP + k] = 1.0 if unal[k] > 1e-6 else 0.0
        pxm[Y_SATN + k] = 1.0 if unal[k] < -1e-6 else 0.0
        pxm[Y_RSP + k] = rsp[k]
        pxm[Y_TQ + k] = tq[k]
    for i in range(4):
        pxm[Y_CMD + i] = u[i] * tmax
    pxm[Y_MODE] = mode


@njit(cache=True, fastmath=_FASTMATH)
def px4_inner_step(mode: int, sp: np.ndarray, x: np.ndarray, landed: bool, tmax: float,
                   pxp: np.ndarray, pxm: np.ndarray, dt: float, scratch: np.ndarray,
                   motor_cmd_out: np.ndarray) -> None:
    """Per physics step: run a controller cycle when one is due, output the held commands."""
    if mode == 0:      # MODE_DISARMED
        px4_reset(pxm, x, pxp)
        for i in range(4):
            motor_cmd_out[i] = 0.0
        return
    period = 1.0 / pxp[X_RATE_HZ]
    pxm[Y_ACC] += dt
    if pxm[Y_ACC] >= period - 1e-9:
        pxm[Y_ACC] -= period
        if pxm[Y_ACC] > period:
            pxm[Y_ACC] = 0.0
        px4_update(mode, sp, x, landed, tmax, pxp, pxm, scratch)
    for i in range(4):
        motor_cmd_out[i] = pxm[Y_CMD + i]
