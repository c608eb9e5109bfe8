"""The position AIFTSMC (eqs. 11-19) and eq. (4): the one implementation, numba kernels.

`companion sim` runs :func:`agent_law_kernel` compiled inside the pilot's tick kernel; the
object API of :mod:`companion.formation.position` (``position_control``, ``FormationAgent``
of `companion fly`) runs the same functions' pure-Python originals (``.py_func``) on lists of
Python floats.  Both do the same IEEE operations in the same order, so they give the same
bits; ``tests/companion/test_position_law.py`` pins both to outputs recorded before the law's
former pure-Python twin was removed.

The helpers take and return scalars or tuples only: a compiled helper called from a
``py_func`` then needs no array conversion.  Derivation and symbols: module docstring of
:mod:`companion.formation.position`.
"""

from __future__ import annotations

import math

from flightcore.jit import kernel
from flightcore.sliding import adapt_gain, dead_zone, sig, sig_smooth

# parameter vector layout (PositionSmcParams.kernel_array)
(LAW_C1, LAW_C2, LAW_C3, LAW_ALPHA, LAW_LAM, LAW_RHO1, LAW_RHO2, LAW_K1_INIT, LAW_K2_INIT,
 LAW_SMOOTH_SIG, LAW_SIG_EPS, LAW_TANH_SIGN, LAW_SIGN_EPS, LAW_BOUNDED, LAW_LEAK, LAW_K1_MAX,
 LAW_K2_MAX, LAW_ANTI_WINDUP, LAW_MASS, LAW_G, LAW_DM_X, LAW_DM_Y, LAW_DM_Z, LAW_TAN_TILT,
 LAW_ACC_MIN, LAW_ACC_MAX, LAW_DEAD_ZONE) = range(27)
LAW_N_PARAMS = 27

# law memory row: integral (3), k1_hat (3), k2_hat (3)
MEM_INTEGRAL, MEM_K1, MEM_K2 = slice(0, 3), slice(3, 6), slice(6, 9)

# output row layout of agent_law_kernel / position_law_kernel
(OUT_F, OUT_THRUST, OUT_ROLL, OUT_PITCH, OUT_YAW, OUT_SAT, OUT_S, OUT_GAINS, OUT_E, OUT_EDOT,
 OUT_TRACK, OUT_MSG_ACC, OUT_F_UNSAT) = (0, 3, 4, 5, 6, 7, 8, 11, 17, 20, 23, 26, 29)
LAW_N_OUT = 32

# neighbour term row: w, pos (3), vel (3), acc (3), offset (3), offset_vel (3), offset_acc (3)
TERM_COLS = 19


@kernel
def consensus_kernel(pos, vel, own_off, terms, n_terms):
    """Return the errors (11)/(12) and the feedforward of (15): ``(e, e_dot, a_ff, D)``.

    The first three are tuples of 3 and ``D = sum w``.  ``own_off`` (9,): own offset, its rate
    and acceleration; ``terms`` rows ``(w, pos, vel, acc, offset, offset_vel, offset_acc)`` of
    the first ``n_terms`` neighbours (the leader: one term ``(1, r, r', r'', 0, 0, 0)``).
    """
    d = 0.0
    sq_x = 0.0
    sq_y = 0.0
    sq_z = 0.0
    sv_x = 0.0
    sv_y = 0.0
    sv_z = 0.0
    sa_x = 0.0
    sa_y = 0.0
    sa_z = 0.0
    for j in range(n_terms):
        t = terms[j]
        w = t[0]
        d += w
        sq_x += w * (t[1] - t[10])
        sq_y += w * (t[2] - t[11])
        sq_z += w * (t[3] - t[12])
        sv_x += w * (t[4] - t[13])
        sv_y += w * (t[5] - t[14])
        sv_z += w * (t[6] - t[15])
        sa_x += w * (t[7] - t[16])
        sa_y += w * (t[8] - t[17])
        sa_z += w * (t[9] - t[18])
    e = (d * (pos[0] - own_off[0]) - sq_x, d * (pos[1] - own_off[1]) - sq_y,
         d * (pos[2] - own_off[2]) - sq_z)
    ed = (d * (vel[0] - own_off[3]) - sv_x, d * (vel[1] - own_off[4]) - sv_y,
          d * (vel[2] - own_off[5]) - sv_z)
    if not d > 0.0:     # no division: the caller reports it (a 0/0 would give nan)
        return e, ed, (0.0, 0.0, 0.0), d
    ff = (own_off[6] + sa_x / d, own_off[7] + sa_y / d, own_off[8] + sa_z / d)
    return e, ed, ff, d


@kernel
def law_axis(e, ed, integral, k1, k2, drag_over_m, vel, acc_ff, c1, c2, c3, inv_c1d,
             smooth, alpha, sig_eps, tanh_sign, lam, sign_eps):
    """One axis of (13), (16), (19): ``(f_unsat, s, sig(e))``."""
    if smooth:
        sg = sig_smooth(e, alpha, sig_eps)
    else:
        sg = sig(e, alpha)
    s = c1 * ed + c2 * e + c3 * integral
    if tanh_sign:
        reach = k1 * s + k2 * abs(s) ** lam * math.tanh(s / sign_eps)
    else:
        reach = k1 * s + k2 * sig(s, lam)
    return drag_over_m * vel + acc_ff - (c2 * ed + c3 * sg + reach) * inv_c1d, s, sg


@kernel
def saturate_kernel(fx, fy, fz, g, acc_min, acc_max, tan_tilt):
    """Limit f like an autopilot: return ``(fx, fy, f_z + g, saturated)``.

    See ``saturate_accel``; the third value is the clamped specific thrust along z, not f_z.
    """
    az = fz + g
    saturated = False
    if az < acc_min:
        az = acc_min
        saturated = True
    elif az > acc_max:
        az = acc_max
        saturated = True
    h2 = fx * fx + fy * fy
    h_max = az * tan_tilt
    rem2 = acc_max * acc_max - az * az
    if h_max * h_max > rem2:
        h_max = math.sqrt(rem2) if rem2 > 0.0 else 0.0
    if h2 > h_max * h_max:
        scale = h_max / math.sqrt(h2)
        fx *= scale
        fy *= scale
        saturated = True
    return fx, fy, az, saturated


@kernel
def advance_axis(dt_s, s, sg, f_unsat, f_sat, saturated, anti_windup, bounded, dead_zone_m_s,
                 integral, k1, k2, rho1, rho2, lam1, leak, k1_init, k1_max, k2_init, k2_max):
    """Explicit-Euler step of one axis' integral (13) and gains (17): ``(I, k1, k2)``."""
    # df/dI < 0 on every axis, so an increment dI = sg*dt moves f by -sign(sg): skip it if
    # that pushes the axis further past its limit (conditional integration).
    if not (saturated and anti_windup and (f_unsat - f_sat) * sg < 0.0):
        integral = integral + dt_s * sg
    freeze_adapt = saturated and anti_windup and bounded
    a = dead_zone(abs(s), dead_zone_m_s)
    g1 = 0.0 if freeze_adapt else a * a
    g2 = 0.0 if freeze_adapt else a ** lam1
    if bounded:
        k1 = adapt_gain(k1, g1, rho1, dt_s, leak, k1_init, k1_init, k1_max)
        k2 = adapt_gain(k2, g2, rho2, dt_s, leak, k2_init, k2_init, k2_max)
    else:
        k1 = k1 + dt_s * rho1 * g1
        k2 = k2 + dt_s * rho2 * g2
    return integral, k1, k2


@kernel
def eq4_kernel(fx, fy, az, yaw_d, mass):
    """Return eq. (4)'s ``(thrust_n, roll, pitch)`` [N, rad] from f and ``az = f_z + g > 0``.

    f is the horizontal specific force, ``az`` the specific thrust along z.
    """
    c = math.cos(yaw_d)
    sn = math.sin(yaw_d)
    norm = math.sqrt(fx * fx + fy * fy + az * az)
    sin_roll = (fx * sn - fy * c) / norm
    if sin_roll > 1.0:
        sin_roll = 1.0
    elif sin_roll < -1.0:
        sin_roll = -1.0
    return mass * norm, math.asin(sin_roll), math.atan((fx * c + fy * sn) / az)


@kernel
def position_law_kernel(e, ed, ff, vel, d, dt_s, mem, prm):
    """Evaluate (13), (16)-(19) and the saturation for one agent.

    The inputs are the consensus error ``e``, ``ed``, feedforward ``ff``, own velocity (tuples
    of 3), ``D`` and the memory ``mem`` (a 9-tuple, layout ``MEM_*``).  Returns ``(f_sat,
    f_z + g after the limit, saturated, s, f_unsat, mem')`` (``mem'`` advanced by ``dt_s``;
    ``dt_s = 0``: unchanged).
    """
    c1 = prm[LAW_C1]
    c2 = prm[LAW_C2]
    c3 = prm[LAW_C3]
    inv_c1d = 1.0 / (c1 * d)
    smooth = prm[LAW_SMOOTH_SIG] != 0.0
    tanh_sign = prm[LAW_TANH_SIGN] != 0.0
    alpha = prm[LAW_ALPHA]
    lam = prm[LAW_LAM]
    sig_eps = prm[LAW_SIG_EPS]
    sign_eps = prm[LAW_SIGN_EPS]
    f0, s0, sg0 = law_axis(e[0], ed[0], mem[0], mem[3], mem[6], prm[LAW_DM_X], vel[0], ff[0],
                           c1, c2, c3, inv_c1d, smooth, alpha, sig_eps, tanh_sign, lam, sign_eps)
    f1, s1, sg1 = law_axis(e[1], ed[1], mem[1], mem[4], mem[7], prm[LAW_DM_Y], vel[1], ff[1],
                           c1, c2, c3, inv_c1d, smooth, alpha, sig_eps, tanh_sign, lam, sign_eps)
    f2, s2, sg2 = law_axis(e[2], ed[2], mem[2], mem[5], mem[8], prm[LAW_DM_Z], vel[2], ff[2],
                           c1, c2, c3, inv_c1d, smooth, alpha, sig_eps, tanh_sign, lam, sign_eps)
    g = prm[LAW_G]
    fx, fy, az, saturated = saturate_kernel(f0, f1, f2, g, prm[LAW_ACC_MIN], prm[LAW_ACC_MAX],
                                            prm[LAW_TAN_TILT])
    fz = az - g
    if dt_s > 0.0:
        anti = prm[LAW_ANTI_WINDUP] != 0.0
        bounded = prm[LAW_BOUNDED] != 0.0
        lam1 = lam + 1.0
        rho1 = prm[LAW_RHO1]
        rho2 = prm[LAW_RHO2]
        leak = prm[LAW_LEAK]
        dz = prm[LAW_DEAD_ZONE]
        k1i = prm[LAW_K1_INIT]
        k1m = prm[LAW_K1_MAX]
        k2i = prm[LAW_K2_INIT]
        k2m = prm[LAW_K2_MAX]
        i0, k10, k20 = advance_axis(dt_s, s0, sg0, f0, fx, saturated, anti, bounded, dz,
                                    mem[0], mem[3], mem[6], rho1, rho2, lam1, leak, k1i, k1m,
                                    k2i, k2m)
        i1, k11, k21 = advance_axis(dt_s, s1, sg1, f1, fy, saturated, anti, bounded, dz,
                                    mem[1], mem[4], mem[7], rho1, rho2, lam1, leak, k1i, k1m,
                                    k2i, k2m)
        i2, k12, k22 = advance_axis(dt_s, s2, sg2, f2, fz, saturated, anti, bounded, dz,
                                    mem[2], mem[5], mem[8], rho1, rho2, lam1, leak, k1i, k1m,
                                    k2i, k2m)
        mem = (i0, i1, i2, k10, k11, k12, k20, k21, k22)
    return (fx, fy, fz), az, saturated, (s0, s1, s2), (f0, f1, f2), mem


@kernel
def agent_law_kernel(pos, vel, own_off, terms, n_terms, r, yaw_d, dt_s, mem, prm, out):
    """Run one agent's tick of (11)-(19) + eq. (4) in place.

    ``mem`` (9,) is advanced by ``dt_s`` (unchanged for ``dt_s == 0``), ``out`` (LAW_N_OUT,)
    gets the command and diagnostics.

    ``pos``, ``vel`` (3,): own state; ``own_off`` (9,): own offset, its velocity and
    acceleration (zero for the leader); ``terms`` (>= n_terms, TERM_COLS): the neighbour terms
    (the leader: one term ``(1, r, r', r'', 0, 0, 0)``); ``r`` (3,) own reference (tracking
    diagnostic).  Returns 0, 1 if eq. (4) is undefined (f_z + g <= 0), 2 if the neighbour
    weights do not sum to > 0.
    """
    e, ed, ff, d = consensus_kernel(pos, vel, own_off, terms, n_terms)
    if not d > 0.0:
        return 2
    m0 = (mem[0], mem[1], mem[2], mem[3], mem[4], mem[5], mem[6], mem[7], mem[8])
    f, az, saturated, s, f_unsat, m1 = position_law_kernel(e, ed, ff, (vel[0], vel[1], vel[2]),
                                                           d, dt_s, m0, prm)
    for k in range(9):
        mem[k] = m1[k]
    if not az > 0.0:
        return 1
    fx, fy, fz = f
    out[OUT_F] = fx
    out[OUT_F + 1] = fy
    out[OUT_F + 2] = fz
    out[OUT_SAT] = 1.0 if saturated else 0.0
    for k in range(3):
        out[OUT_S + k] = s[k]
        out[OUT_F_UNSAT + k] = f_unsat[k]
        out[OUT_GAINS + 2 * k] = m0[3 + k]       # the gains before this tick's update
        out[OUT_GAINS + 2 * k + 1] = m0[6 + k]
    thrust, roll, pitch = eq4_kernel(fx, fy, az, yaw_d, prm[LAW_MASS])
    out[OUT_THRUST] = thrust
    out[OUT_ROLL] = roll
    out[OUT_PITCH] = pitch
    out[OUT_YAW] = yaw_d
    for k in range(3):
        out[OUT_E + k] = e[k]
        out[OUT_EDOT + k] = ed[k]
        out[OUT_TRACK + k] = pos[k] - r[k]
    out[OUT_MSG_ACC] = fx - prm[LAW_DM_X] * vel[0]
    out[OUT_MSG_ACC + 1] = fy - prm[LAW_DM_Y] * vel[1]
    out[OUT_MSG_ACC + 2] = fz - prm[LAW_DM_Z] * vel[2]
    return 0
