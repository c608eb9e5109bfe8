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

from flightcore.jit import kernel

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
X_GB = 28          # (5) gyro biquad coefficients b0, b1, b2, a1, a2 (derived: rate, cutoff)
X_DB = 33          # (5) D-term biquad coefficients (derived)
N_PX = 38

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
    # the filters' coefficients change only with these parameters, not per cycle
    a[X_GB:X_GB + 5] = biquad_coeffs(a[X_RATE_HZ], a[X_GYRO_FC])
    a[X_DB:X_DB + 5] = biquad_coeffs(a[X_RATE_HZ], a[X_DGYRO_FC])
    return a


def default_px4_param_array() -> np.ndarray:
    """``px4_param_array`` of the SITL defaults (the served parameter table)."""
    from sim_bridge.autopilot.params import ParamStore

    return px4_param_array(ParamStore().f)


# --- small helpers ---------------------------------------------------------------------------
# The controller cycle's helpers take and return scalars and tuples (registers); written that
# way when array arguments still cost numba two atomic reference-count updates per call, before
# flightcore.jit turned reference counting off.

@kernel(fastmath=_FASTMATH)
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


@kernel(fastmath=_FASTMATH)
def _biquad(x: float, d1: float, d2: float, b0: float, b1: float, b2: float, a1: float,
            a2: float):
    """Direct form II: return (output, new first delay element); the second becomes ``d1``."""
    d0 = x - d1 * a1 - d2 * a2
    return b0 * d0 + b1 * d1 + b2 * d2, d0


@kernel(fastmath=_FASTMATH)
def euler_to_quat(phi: float, theta: float, psi: float):
    """Hamilton (w, x, y, z) of R = Rz(psi) Ry(theta) Rx(phi) (body -> world)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@kernel(fastmath=_FASTMATH)
def qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Return the Hamilton product a * b of two quaternions given as (w, x, y, z) scalars."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@kernel(fastmath=_FASTMATH)
def _qnorm(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@kernel(fastmath=_FASTMATH)
def _dcm_z(w, x, y, z):
    """Third column of the rotation matrix (body z axis in the world frame)."""
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z


@kernel(fastmath=_FASTMATH)
def euler_rates_to_body(phi: float, theta: float, dphi: float, dtheta: float, dpsi: float):
    """Body rates (p, q, r) of Z-Y-X Euler rates."""
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return dphi - st * dpsi, cp * dtheta + sp * ct * dpsi, -sp * dtheta + cp * ct * dpsi


@kernel(fastmath=_FASTMATH)
def attitude_rate_setpoint(q0, q1, q2, q3, d0, d1, d2, d3, gains):
    """Run PX4 AttitudeControl::update: return the clamped body-rate setpoint (3 floats).

    From the current q and desired qd (body -> world); ``gains`` = (MC_ROLL_P, MC_PITCH_P,
    MC_YAW_P, MC_YAW_WEIGHT, the three MC_*RATE_MAX [rad/s]).
    """
    yaw_w = gains[3]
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
    g_yaw = gains[2]
    if yaw_w > 1e-4:
        g_yaw = g_yaw / yaw_w
    return (_clamp(gains[0] * (s * f1), gains[4]), _clamp(gains[1] * (s * f2), gains[5]),
            _clamp(g_yaw * (s * f3), gains[6]))


@kernel(fastmath=_FASTMATH)
def _clamp(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)


@kernel(fastmath=_FASTMATH)
def _desat_gain(u, vec, umin: float, umax: float) -> float:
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


@kernel(fastmath=_FASTMATH)
def _add(u, g: float, vec):
    return (u[0] + g * vec[0], u[1] + g * vec[1], u[2] + g * vec[2], u[3] + g * vec[3])


@kernel(fastmath=_FASTMATH)
def _desaturate(u, vec, umin: float, umax: float, increase_only: bool):
    """Return ``u`` (4-tuple) moved along ``vec`` out of [umin, umax] (half a second pass)."""
    g = _desat_gain(u, vec, umin, umax)
    if increase_only and g < 0.0:
        return u
    u = _add(u, g, vec)
    return _add(u, 0.5 * _desat_gain(u, vec, umin, umax), vec)


# Motor order and torque signs of the plant (eq. (2)): roll = l(-T1+T2+T3-T4),
# pitch = l(T1-T2+T3-T4), yaw = kappa(-T1-T2+T3+T4) (body FLU); per unit normalised torque.
_VR = (-_SQRT1_2, _SQRT1_2, _SQRT1_2, -_SQRT1_2)
_VP = (_SQRT1_2, -_SQRT1_2, _SQRT1_2, -_SQRT1_2)
_VY = (-1.0, -1.0, 1.0, 1.0)
_VT = (-1.0, -1.0, -1.0, -1.0)    # d u / d thrust_z (thrust_z = -collective)


@kernel(fastmath=_FASTMATH)
def allocate_px4(thrust: float, tq0: float, tq1: float, tq2: float, airmode: int):
    """Allocate normalised collective ``thrust`` and torque (tq0, tq1, tq2) to 4 actuators.

    Returns ``(u, unalloc)``: ``u`` the 4 actuators in [0, 1], ``unalloc`` the demanded minus
    achieved normalised torque (3).
    """
    if airmode == 2:
        u = (thrust + _VR[0] * tq0 + _VP[0] * tq1 + _VY[0] * tq2,
             thrust + _VR[1] * tq0 + _VP[1] * tq1 + _VY[1] * tq2,
             thrust + _VR[2] * tq0 + _VP[2] * tq1 + _VY[2] * tq2,
             thrust + _VR[3] * tq0 + _VP[3] * tq1 + _VY[3] * tq2)
        u = _desaturate(u, _VT, 0.0, 1.0, False)
        u = _desaturate(u, _VY, 0.0, 1.0, False)
    else:
        u = (thrust + _VR[0] * tq0 + _VP[0] * tq1, thrust + _VR[1] * tq0 + _VP[1] * tq1,
             thrust + _VR[2] * tq0 + _VP[2] * tq1, thrust + _VR[3] * tq0 + _VP[3] * tq1)
        if airmode == 1:
            u = _desaturate(u, _VT, 0.0, 1.0, False)
        else:
            u = _desaturate(u, _VT, 0.0, 1.0, True)     # only reduce thrust
            u = _desaturate(u, _VR, 0.0, 1.0, False)
            u = _desaturate(u, _VP, 0.0, 1.0, False)
        # yaw: added, desaturated against a 15 % raised upper limit, then thrust reduced
        u = _add(u, tq2, _VY)
        u = _desaturate(u, _VY, 0.0, 1.15, False)
        u = _desaturate(u, _VT, 0.0, 1.0, True)
    u = (min(max(u[0], 0.0), 1.0), min(max(u[1], 0.0), 1.0), min(max(u[2], 0.0), 1.0),
         min(max(u[3], 0.0), 1.0))
    ar = 0.0
    ap = 0.0
    ay = 0.0
    for k in range(4):
        ar += _VR[k] * u[k]
        ap += _VP[k] * u[k]
        ay += _VY[k] * u[k]
    return u, (tq0 - 0.5 * ar, tq1 - 0.5 * ap, tq2 - 0.25 * ay)


@kernel(fastmath=_FASTMATH)
def px4_reset(pxm: np.ndarray, x: np.ndarray, pxp: np.ndarray) -> None:
    """Memory of a vehicle at rest in plant state ``x`` (filters at the current rate)."""
    for j in range(Y_EERR):
        pxm[j] = 0.0
    a1, a2 = pxp[X_GB + 3], pxp[X_GB + 4]
    w0, w1, w2 = euler_rates_to_body(x[6], x[7], x[9], x[10], x[11])
    for k in range(3):
        w = w0 if k == 0 else (w1 if k == 1 else w2)
        d = w / (1.0 + a1 + a2)          # the delay elements of the steady state at w
        pxm[Y_GF + 2 * k] = d
        pxm[Y_GF + 2 * k + 1] = d
        pxm[Y_DF + 2 * k] = 0.0
        pxm[Y_DF + 2 * k + 1] = 0.0
        pxm[Y_WPREV + k] = w
        pxm[Y_WF + k] = w
    pxm[Y_ACC] = 1.0 / pxp[X_RATE_HZ]     # the first step updates at once
    pxm[Y_MODE] = -1.0


@kernel(fastmath=_FASTMATH)
def px4_cycle_due(since_s: float, period_s: float, dt: float):
    """Advance a controller clock one physics step: (a cycle is due, new time since the last)."""
    acc = since_s + dt
    due = acc >= period_s - 1e-9
    if due:
        acc -= period_s
        if acc > period_s:
            acc = 0.0
    return due, acc


@kernel(fastmath=_FASTMATH)
def _rate_axis(rsp: float, wf: float, af: float, integ: float, kp: float, ki: float,
               kd: float, kff: float, lim: float, sat_pos: bool, sat_neg: bool, landed: bool,
               dt: float):
    """Return RateControl's (torque, new integrator) on one axis; it integrates after output."""
    e = rsp - wf
    tq = kp * e + integ - kd * af + kff * rsp
    if not landed:
        if sat_pos:
            e = min(e, 0.0)
        if sat_neg:
            e = max(e, 0.0)
        f = e / (400.0 * _DEG)
        f = max(0.0, 1.0 - f * f)
        i_new = integ + f * ki * e * dt
        if math.isfinite(i_new):
            integ = min(max(i_new, -lim), lim)
    return tq, integ


@kernel(fastmath=_FASTMATH)
def px4_update(i: int, mode: int, sp: np.ndarray, roll: float, pitch: float, yaw: float,
               w0: float, w1: float, w2: float, landed: bool, tmax: float,
               pxp: np.ndarray, pxm: np.ndarray) -> None:
    """Run one controller cycle (1 / X_RATE_HZ) of vehicle ``i``: set its held motor commands.

    True attitude (roll, pitch, yaw) [rad] and body rates (w0, w1, w2) [rad/s; FLU], setpoint
    row ``sp[i] = [mode, thrust_n, a0, a1, a2]`` (Euler angles for ATTITUDE, body rates FLU for
    RATES) -> held motor commands ``pxm[i, Y_CMD:Y_CMD+4]`` [N].
    """
    fs = pxp[i, X_RATE_HZ]
    dt = 1.0 / fs
    # sensor path: gyro biquad, then the D-term biquad on the filtered rate's derivative
    for k in range(3):
        w = w0 if k == 0 else (w1 if k == 1 else w2)
        j = Y_GF + 2 * k
        d1 = pxm[i, j]
        wf, pxm[i, j] = _biquad(w, d1, pxm[i, j + 1], pxp[i, X_GB], pxp[i, X_GB + 1],
                                pxp[i, X_GB + 2], pxp[i, X_GB + 3], pxp[i, X_GB + 4])
        pxm[i, j + 1] = d1
        acc = (wf - pxm[i, Y_WPREV + k]) * fs
        j = Y_DF + 2 * k
        d1 = pxm[i, j]
        pxm[i, Y_AF + k], pxm[i, j] = _biquad(acc, d1, pxm[i, j + 1], pxp[i, X_DB],
                                              pxp[i, X_DB + 1], pxp[i, X_DB + 2],
                                              pxp[i, X_DB + 3], pxp[i, X_DB + 4])
        pxm[i, j + 1] = d1
        pxm[i, Y_WPREV + k] = wf
        pxm[i, Y_WF + k] = wf
    wf0, wf1, wf2 = pxm[i, Y_WF], pxm[i, Y_WF + 1], pxm[i, Y_WF + 2]
    af0, af1, af2 = pxm[i, Y_AF], pxm[i, Y_AF + 1], pxm[i, Y_AF + 2]
    if mode == 1:      # MODE_ATTITUDE
        # PX4 controls on its EKF estimate: the true attitude plus the estimate error
        q0, q1, q2, q3 = euler_to_quat(roll + pxm[i, Y_EERR], pitch + pxm[i, Y_EERR + 1],
                                       yaw + pxm[i, Y_EERR + 2])
        d0, d1, d2, d3 = euler_to_quat(sp[i, 2], sp[i, 3], sp[i, 4])
        gains = (pxp[i, X_ATT_P], pxp[i, X_ATT_P + 1], pxp[i, X_ATT_P + 2], pxp[i, X_YAW_W],
                 pxp[i, X_RMAX], pxp[i, X_RMAX + 1], pxp[i, X_RMAX + 2])
        r0, r1, r2 = attitude_rate_setpoint(q0, q1, q2, q3, d0, d1, d2, d3, gains)
    else:              # MODE_RATES: body rates as sent
        r0, r1, r2 = sp[i, 2], sp[i, 3], sp[i, 4]
    # rate controller
    tq0, pxm[i, Y_INT] = _rate_axis(
        r0, wf0, af0, pxm[i, Y_INT], pxp[i, X_RP], pxp[i, X_RI], pxp[i, X_RD], pxp[i, X_RFF],
        pxp[i, X_ILIM], pxm[i, Y_SATP] > 0.5, pxm[i, Y_SATN] > 0.5, landed, dt)
    tq1, pxm[i, Y_INT + 1] = _rate_axis(
        r1, wf1, af1, pxm[i, Y_INT + 1], pxp[i, X_RP + 1], pxp[i, X_RI + 1], pxp[i, X_RD + 1],
        pxp[i, X_RFF + 1], pxp[i, X_ILIM + 1], pxm[i, Y_SATP + 1] > 0.5,
        pxm[i, Y_SATN + 1] > 0.5, landed, dt)
    tq2, pxm[i, Y_INT + 2] = _rate_axis(
        r2, wf2, af2, pxm[i, Y_INT + 2], pxp[i, X_RP + 2], pxp[i, X_RI + 2], pxp[i, X_RD + 2],
        pxp[i, X_RFF + 2], pxp[i, X_ILIM + 2], pxm[i, Y_SATP + 2] > 0.5,
        pxm[i, Y_SATN + 2] > 0.5, landed, dt)
    fc = pxp[i, X_YAW_TQ_FC]
    if fc > 0.0:
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * fc))
        pxm[i, Y_YTQ] += alpha * (tq2 - pxm[i, Y_YTQ])
        tq2 = pxm[i, Y_YTQ]
    thrust = sp[i, 1] / (4.0 * tmax)
    thrust = min(max(thrust, 0.0), 1.0)
    u, unal = allocate_px4(thrust, tq0, tq1, tq2, int(pxp[i, X_AIRMODE]))
    rsp = (r0, r1, r2)
    tqs = (tq0, tq1, tq2)
    for k in range(3):
        pxm[i, Y_SATP + k] = 1.0 if unal[k] > 1e-6 else 0.0
        pxm[i, Y_SATN + k] = 1.0 if unal[k] < -1e-6 else 0.0
        pxm[i, Y_RSP + k] = rsp[k]
        pxm[i, Y_TQ + k] = tqs[k]
    for k in range(4):
        pxm[i, Y_CMD + k] = u[k] * tmax
    pxm[i, Y_MODE] = mode
