"""Position AIFTSMC of the paper, eqs. (11)-(19), and the thrust/attitude map of eq. (4).

Pure functions, no I/O, no clock: ``position_control(t_s, dt_s, err, memory, params) ->
(f_virtual, memory', diagnostics)``.  Vectors are ``tuple[float, float, float]`` in ENU
(any length-3 sequence is accepted as input); plain floats and ``math`` keep one call at a
few microseconds (the in-process sim calls three agents at up to 1 kHz).

Formation error with time-varying offsets (derivation in ``docs/notes/formation.md``).
Every vehicle *j* publishes its offset ``o_j(t) = delta_j + Delta_j(t)`` (nominal slot plus
APF deflection; the leader's ``delta_0 = 0``).  With ``q_j = xi_j - o_j``::

    e_i    = sum_j w_ij (q_i - q_j)                 (= eq. 11 with delta_ij = o_i - o_j)
    e_i'   = sum_j w_ij (q_i' - q_j')
    e_i''  = D_i (xi_i'' - a_ff,i),    D_i = sum_j w_ij,
    a_ff,i = o_i'' + sum_j w_ij (xi_j'' - o_j'') / D_i

(w_ij = a_ij for followers, b_i for the leader).  The leader itself has one "neighbour", its
reference ``r_0`` with weight 1 and zero offsets, so ``e_0 = xi_0 - r_0`` and ``a_ff = r_0''``.
With eq. (1) written with the drag *acceleration* ``k/m xi'`` (the paper's (15)/(19) drop the
1/m), ``xi'' = f - (k/m) xi' + d/m`` and (14) with the reaching law (16) gives, per axis::

    s = c1 e' + c2 e + c3 I,        I' = sig(e, alpha)                           (13)
    f = (k/m) xi' + a_ff + (-c2 e' - c3 sig(e, alpha) - k1 s - k2 sig(s, lam)) / (c1 D)   (19)
    k1' = rho1 |s|^2,  k2' = rho2 |s|^(lam+1)                                    (17)

Variants (:class:`PositionSmcParams`): ``sig_mode`` literal ``|e|^a sgn(e)`` or the C1
``sig_smooth``; ``sign_mode`` literal ``sign(s)`` or a ``tanh(s/eps)`` boundary layer in the
reaching term; ``adaptive_mode`` ``"paper"`` (17), monotone and unbounded, or ``"bounded"``
(leakage towards the initial gain and projection onto ``[k_init, k_max]`` via
:func:`companion.formation.sliding.adapt_gain`, adaptation frozen while the command saturates);
``adapt_dead_zone_m_s`` > 0 adapts on ``max(|s| - width, 0)`` instead of ``|s|`` (a dead-zone
modification: estimate noise alone keeps ``|s|`` at 0.1-0.4 m/s on PX4 and would otherwise
ratchet the gains up until the command sits at its tilt limit, docs/paper-notes.md).
The command ``f`` is saturated like an autopilot (:func:`saturate_accel`: vertical first,
then horizontal within the tilt and total-thrust limits); the integral ``I`` is not advanced on
an axis whose increment would push that axis deeper into saturation (conditional integration).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from companion.formation import sliding

Vec3 = tuple[float, float, float]
SigMode = Literal["literal", "smooth"]
SignMode = Literal["literal", "tanh"]
AdaptiveMode = Literal["bounded", "paper"]

# The numba kernels of sliding.py cost ~0.2 us per call from Python (dispatch); their
# pure-Python originals are about twice as fast when called from Python, and stay one definition.
_sig = sliding.sig.py_func
_sig_smooth = sliding.sig_smooth.py_func
_adapt_gain = sliding.adapt_gain.py_func
_dead_zone = sliding.dead_zone.py_func

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


def vec3(v: Sequence[float]) -> Vec3:
    """A length-3 sequence (tuple, list, ndarray) as a tuple of Python floats."""
    if type(v) is tuple and len(v) == 3:
        return v  # type: ignore[return-value]
    tolist = getattr(v, "tolist", None)
    x, y, z = tolist() if tolist is not None else v
    return (float(x), float(y), float(z))


@dataclass(frozen=True, slots=True)
class PositionSmcParams:
    """Gains, variants and vehicle limits of the position AIFTSMC (same gains on x, y, z).

    Table I defaults: c1=1, c2=2.031, c3=0.051, alpha=0.25, rho1=1.2, rho2=3.  ``lam`` is 0.5,
    not Table I's 1.2, because (16) requires 0 < lambda < 1 (finite-time reaching, Lemma 1);
    :meth:`paper_literal` selects 1.2.  ``k1_init``/``k2_init`` are not given by the paper (see
    notes): k1(0)=2 /s puts the reaching pole next to the sliding pole c2/c1=2.03 /s.

    Vehicle part: ``mass_kg``, ``gravity_m_s2`` (paper: 1.6 kg, 9.8 m/s^2),
    ``drag_n_s_m`` = the k of eq. (1) per axis [N s/m] (set from the vehicle model),
    ``max_tilt_rad`` [rad], thrust range ``[thrust_min_n, thrust_max_n]`` [N]
    (default max = 4 motors x 8 N x margin 0.9 = 28.8 N, min = 10 % of 4 x 8 N).
    """

    c1: float = 1.0
    c2: float = 2.031
    c3: float = 0.051
    alpha: float = 0.25
    lam: float = 0.5
    rho1: float = 1.2
    rho2: float = 3.0
    k1_init: float = 2.0
    k2_init: float = 0.5
    sig_mode: SigMode = "smooth"
    sig_eps_m: float = 0.02
    sign_mode: SignMode = "tanh"
    sign_eps_m_s: float = 0.02
    adaptive_mode: AdaptiveMode = "bounded"
    leak_per_s: float = 0.05
    k1_max: float = 8.0
    k2_max: float = 5.0
    adapt_dead_zone_m_s: float = 0.0
    anti_windup: bool = True
    mass_kg: float = 1.6
    gravity_m_s2: float = 9.8
    drag_n_s_m: Vec3 = (0.0, 0.0, 0.0)
    max_tilt_rad: float = math.radians(25.0)
    thrust_max_n: float = 4 * 8.0 * 0.9
    thrust_min_n: float = 0.1 * 4 * 8.0
    # derived, set in __post_init__
    _drag_over_m: Vec3 = field(init=False, repr=False, compare=False)
    _tan_tilt: float = field(init=False, repr=False, compare=False)
    _acc_min: float = field(init=False, repr=False, compare=False)
    _acc_max: float = field(init=False, repr=False, compare=False)
    _smooth_sig: bool = field(init=False, repr=False, compare=False)
    _tanh_sign: bool = field(init=False, repr=False, compare=False)
    _bounded: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"PositionSmcParams.{name} {why}, got {getattr(self, name)!r}")

        for name in ("c1", "c2", "c3", "mass_kg", "gravity_m_s2", "thrust_max_n"):
            if not getattr(self, name) > 0.0:
                raise bad(name, "must be > 0")
        # alpha = 1 and lam = 0 are the linear baseline (companion.formation.baselines)
        if not 0.0 < self.alpha <= 1.0:
            raise bad("alpha", "must be in (0, 1] (eq. 13; 1 = linear integral)")
        if not self.lam >= 0.0:
            raise bad("lam", "must be >= 0 (0 = constant switching gain)")
        for name in ("rho1", "rho2", "k1_init", "k2_init", "leak_per_s", "thrust_min_n",
                     "adapt_dead_zone_m_s"):
            if not getattr(self, name) >= 0.0:
                raise bad(name, "must be >= 0")
        if self.sig_mode not in ("literal", "smooth"):
            raise bad("sig_mode", "must be 'literal' or 'smooth'")
        if self.sign_mode not in ("literal", "tanh"):
            raise bad("sign_mode", "must be 'literal' or 'tanh'")
        if self.adaptive_mode not in ("bounded", "paper"):
            raise bad("adaptive_mode", "must be 'bounded' or 'paper'")
        if self.sig_mode == "smooth" and not self.sig_eps_m > 0.0:
            raise bad("sig_eps_m", "must be > 0 for sig_mode='smooth'")
        if self.sign_mode == "tanh" and not self.sign_eps_m_s > 0.0:
            raise bad("sign_eps_m_s", "must be > 0 for sign_mode='tanh'")
        if self.adaptive_mode == "bounded":
            if not self.k1_max >= self.k1_init:
                raise bad("k1_max", "must be >= k1_init")
            if not self.k2_max >= self.k2_init:
                raise bad("k2_max", "must be >= k2_init")
        if not 0.0 < self.max_tilt_rad < math.pi / 2:
            raise bad("max_tilt_rad", "must be in (0, pi/2)")
        if not self.thrust_min_n < self.mass_kg * self.gravity_m_s2 < self.thrust_max_n:
            raise ValueError("PositionSmcParams: need thrust_min_n < mass_kg*gravity_m_s2 < "
                             f"thrust_max_n, got {self.thrust_min_n} < "
                             f"{self.mass_kg * self.gravity_m_s2} < {self.thrust_max_n}")
        drag = vec3(self.drag_n_s_m)
        if min(drag) < 0.0:
            raise bad("drag_n_s_m", "must be >= 0")
        put = object.__setattr__
        put(self, "drag_n_s_m", drag)
        put(self, "_drag_over_m", tuple(k / self.mass_kg for k in drag))
        put(self, "_tan_tilt", math.tan(self.max_tilt_rad))
        put(self, "_acc_min", self.thrust_min_n / self.mass_kg)
        put(self, "_acc_max", self.thrust_max_n / self.mass_kg)
        put(self, "_smooth_sig", self.sig_mode == "smooth")
        put(self, "_tanh_sign", self.sign_mode == "tanh")
        put(self, "_bounded", self.adaptive_mode == "bounded")

    @classmethod
    def paper_literal(cls, **overrides: object) -> PositionSmcParams:
        """Table I as printed (lambda = 1.2), literal sig/sign, unbounded adaptive law (17)."""
        kw: dict[str, object] = dict(lam=1.2, sig_mode="literal", sign_mode="literal",
                                     adaptive_mode="paper")
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]

    def kernel_array(self) -> np.ndarray:
        """The parameters packed for :func:`agent_law_kernel` (layout ``LAW_*`` below)."""
        dm = self._drag_over_m
        return np.array([self.c1, self.c2, self.c3, self.alpha, self.lam, self.rho1, self.rho2,
                         self.k1_init, self.k2_init, float(self._smooth_sig), self.sig_eps_m,
                         float(self._tanh_sign), self.sign_eps_m_s, float(self._bounded),
                         self.leak_per_s, self.k1_max, self.k2_max, float(self.anti_windup),
                         self.mass_kg, self.gravity_m_s2, dm[0], dm[1], dm[2], self._tan_tilt,
                         self._acc_min, self._acc_max, self.adapt_dead_zone_m_s],
                        dtype=np.float64)


@dataclass(frozen=True, slots=True)
class PositionSmcMemory:
    """Law state between calls: integral of sig(e) [m^alpha s], adaptive gains, per axis."""

    integral: Vec3
    k1_hat: Vec3
    k2_hat: Vec3

    @classmethod
    def initial(cls, params: PositionSmcParams) -> PositionSmcMemory:
        """Zero integral, gains at ``k1_init``/``k2_init``."""
        k1, k2 = params.k1_init, params.k2_init
        return cls(_ZERO3, (k1, k1, k1), (k2, k2, k2))


@dataclass(frozen=True, slots=True)
class ConsensusError:
    """Inputs of the law for one vehicle (see module docstring).

    ``e_enu_m`` / ``e_dot_enu_m_s``: formation error (11) and its rate (12) [m; m/s, ENU];
    ``acc_ff_enu_m_s2``: feedforward ``a_ff`` [m/s^2]; ``vel_enu_m_s``: own velocity (drag
    term); ``weight_sum``: ``D_i = sum_j a_ij + b_i`` (1 for the leader).
    """

    e_enu_m: Vec3
    e_dot_enu_m_s: Vec3
    acc_ff_enu_m_s2: Vec3
    vel_enu_m_s: Vec3
    weight_sum: float


@dataclass(frozen=True, slots=True)
class PositionSmcDiagnostics:
    """Per-call internals: sliding surface s [m/s], unsaturated command [m/s^2], saturation flag."""

    s: Vec3
    f_unsat_enu_m_s2: Vec3
    saturated: bool


# A neighbour term of the consensus error: (weight, pos, vel, acc, offset, offset_vel, offset_acc).
NeighbourTerm = tuple[float, Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]


def consensus_error(pos_enu_m: Vec3, vel_enu_m_s: Vec3, offset_enu_m: Vec3,
                    offset_vel_enu_m_s: Vec3, offset_acc_enu_m_s2: Vec3,
                    terms: Iterable[NeighbourTerm]) -> ConsensusError:
    """Errors (11)/(12) and the feedforward of (15) from own data and neighbour terms.

    Each term is ``(w, pos, vel, acc, offset, offset_vel, offset_acc)`` of a neighbour *j*
    (``acc`` = its expected acceleration).  For the leader pass one term
    ``(1, r, r', r'', 0, 0, 0)`` and zero own offsets.
    """
    px, py, pz = pos_enu_m
    vx, vy, vz = vel_enu_m_s
    ox, oy, oz = offset_enu_m
    ovx, ovy, ovz = offset_vel_enu_m_s
    d = sq_x = sq_y = sq_z = sv_x = sv_y = sv_z = sa_x = sa_y = sa_z = 0.0
    for w, p, v, a, o, ov, oa in terms:
        d += w
        sq_x += w * (p[0] - o[0])
        sq_y += w * (p[1] - o[1])
        sq_z += w * (p[2] - o[2])
        sv_x += w * (v[0] - ov[0])
        sv_y += w * (v[1] - ov[1])
        sv_z += w * (v[2] - ov[2])
        sa_x += w * (a[0] - oa[0])
        sa_y += w * (a[1] - oa[1])
        sa_z += w * (a[2] - oa[2])
    if not d > 0.0:
        raise ValueError("consensus_error: the weights of the neighbour terms must sum to > 0")
    oax, oay, oaz = offset_acc_enu_m_s2
    return ConsensusError(
        (d * (px - ox) - sq_x, d * (py - oy) - sq_y, d * (pz - oz) - sq_z),
        (d * (vx - ovx) - sv_x, d * (vy - ovy) - sv_y, d * (vz - ovz) - sv_z),
        (oax + sa_x / d, oay + sa_y / d, oaz + sa_z / d),
        (vx, vy, vz), d)


def _reach(s: float, k1: float, k2: float, p: PositionSmcParams) -> float:
    """``k1 s + k2 |s|^lam sign(s)`` (sign literal or tanh boundary layer)."""
    if p._tanh_sign:
        return k1 * s + k2 * abs(s) ** p.lam * math.tanh(s / p.sign_eps_m_s)
    return k1 * s + k2 * _sig(s, p.lam)


def _sig_e(e: float, p: PositionSmcParams) -> float:
    if p._smooth_sig:
        return _sig_smooth(e, p.alpha, p.sig_eps_m)
    return _sig(e, p.alpha)


def position_control(t_s: float, dt_s: float, err: ConsensusError, memory: PositionSmcMemory,
                     params: PositionSmcParams
                     ) -> tuple[Vec3, PositionSmcMemory, PositionSmcDiagnostics]:
    """One step of (13), (16)-(19): virtual acceleration f [m/s^2; ENU], saturated.

    ``dt_s`` is the time since the previous call; the returned memory is advanced by it
    (explicit Euler, using this call's s and sig(e)); ``dt_s = 0`` returns ``memory`` unchanged
    (first call).  ``t_s`` is not used by the law (it is time invariant); it is part of the
    control-law signature.  Returns ``(f_sat, memory', diagnostics)``.
    """
    p = params
    c1, c2, c3 = p.c1, p.c2, p.c3
    inv_c1d = 1.0 / (c1 * err.weight_sum)
    e3, ed3, ff3, v3 = err.e_enu_m, err.e_dot_enu_m_s, err.acc_ff_enu_m_s2, err.vel_enu_m_s
    integ3, k1_3, k2_3 = memory.integral, memory.k1_hat, memory.k2_hat
    dm3 = p._drag_over_m
    s_l = [0.0, 0.0, 0.0]
    sg_l = [0.0, 0.0, 0.0]
    f_l = [0.0, 0.0, 0.0]
    smooth, tanh_sign = p._smooth_sig, p._tanh_sign
    alpha, lam, eps_e, eps_s = p.alpha, p.lam, p.sig_eps_m, p.sign_eps_m_s
    for k in range(3):   # _sig_e and _reach inlined (same operations, fewer calls)
        e = e3[k]
        ed = ed3[k]
        sg = _sig_smooth(e, alpha, eps_e) if smooth else _sig(e, alpha)
        s = c1 * ed + c2 * e + c3 * integ3[k]
        if tanh_sign:
            reach = k1_3[k] * s + k2_3[k] * abs(s) ** lam * math.tanh(s / eps_s)
        else:
            reach = k1_3[k] * s + k2_3[k] * _sig(s, lam)
        f_l[k] = (dm3[k] * v3[k] + ff3[k] - (c2 * ed + c3 * sg + reach) * inv_c1d)
        s_l[k] = s
        sg_l[k] = sg
    f_unsat: Vec3 = (f_l[0], f_l[1], f_l[2])
    f_sat, saturated = saturate_accel(f_unsat, p)
    if dt_s > 0.0:
        memory = _advance_memory(dt_s, s_l, sg_l, f_unsat, f_sat, saturated, memory, p)
    elif dt_s < 0.0:
        raise ValueError(f"position_control: dt_s must be >= 0, got {dt_s}")
    return f_sat, memory, PositionSmcDiagnostics((s_l[0], s_l[1], s_l[2]), f_unsat, saturated)


def _advance_memory(dt_s: float, s_l: list[float], sg_l: list[float], f_unsat: Vec3,
                    f_sat: Vec3, saturated: bool, memory: PositionSmcMemory,
                    p: PositionSmcParams) -> PositionSmcMemory:
    integ3, k1_3, k2_3 = memory.integral, memory.k1_hat, memory.k2_hat
    i_l = list(integ3)
    k1_l = list(k1_3)
    k2_l = list(k2_3)
    lam1 = p.lam + 1.0
    freeze_adapt = saturated and p.anti_windup and p._bounded
    for k in range(3):
        sg = sg_l[k]
        # df/dI < 0 on every axis, so an increment dI = sg*dt moves f by -sign(sg): skip it if
        # that pushes the axis further past its limit (conditional integration).
        if not (saturated and p.anti_windup and (f_unsat[k] - f_sat[k]) * sg < 0.0):
            i_l[k] = integ3[k] + dt_s * sg
        a = _dead_zone(abs(s_l[k]), p.adapt_dead_zone_m_s)
        g1 = 0.0 if freeze_adapt else a * a
        g2 = 0.0 if freeze_adapt else a ** lam1
        if p._bounded:
            k1_l[k] = _adapt_gain(k1_3[k], g1, p.rho1, dt_s, p.leak_per_s, p.k1_init,
                                  p.k1_init, p.k1_max)
            k2_l[k] = _adapt_gain(k2_3[k], g2, p.rho2, dt_s, p.leak_per_s, p.k2_init,
                                  p.k2_init, p.k2_max)
        else:
            k1_l[k] = k1_3[k] + dt_s * p.rho1 * g1
            k2_l[k] = k2_3[k] + dt_s * p.rho2 * g2
    return PositionSmcMemory((i_l[0], i_l[1], i_l[2]), (k1_l[0], k1_l[1], k1_l[2]),
                             (k2_l[0], k2_l[1], k2_l[2]))


def saturate_accel(f_enu_m_s2: Vec3, params: PositionSmcParams) -> tuple[Vec3, bool]:
    """Limit the virtual acceleration like an autopilot; returns ``(f_sat, saturated)``.

    Vertical first: the specific thrust along z, ``f_z + g``, is clamped to
    ``[thrust_min_n, thrust_max_n] / m`` (so eq. (4) is always defined, ``f_z + g > 0``).  The
    horizontal part is then scaled down (direction kept) to the smaller of the tilt limit
    ``(f_z + g) tan(max_tilt)`` and what the remaining thrust allows,
    ``sqrt((T_max/m)^2 - (f_z + g)^2)``.
    """
    p = params
    fx, fy, fz = f_enu_m_s2
    g = p.gravity_m_s2
    az = fz + g
    saturated = False
    if az < p._acc_min:
        az = p._acc_min
        saturated = True
    elif az > p._acc_max:
        az = p._acc_max
        saturated = True
    h2 = fx * fx + fy * fy
    h_max = az * p._tan_tilt
    rem2 = p._acc_max * p._acc_max - az * az
    if h_max * h_max > rem2:
        h_max = math.sqrt(rem2) if rem2 > 0.0 else 0.0
    if h2 > h_max * h_max:
        scale = h_max / math.sqrt(h2)
        fx *= scale
        fy *= scale
        saturated = True
    return (fx, fy, az - g), saturated


def thrust_attitude_from_accel(f_enu_m_s2: Vec3, yaw_d_rad: float, mass_kg: float,
                               gravity_m_s2: float) -> tuple[float, float, float]:
    """Eq. (4): collective thrust [N] and desired roll, pitch [rad] from the virtual input f.

    ENU/FLU, ``R_body2enu = Rz(psi) Ry(theta) Rx(phi)``: at yaw 0 a positive pitch (nose down)
    accelerates towards +x and a positive roll towards -y (eq. 1: ``a_y = -sin(phi) u/m``).
    Exact inverse of eq. (3) for ``f_z + g > 0`` (guaranteed after :func:`saturate_accel`).
    """
    fx, fy, fz = f_enu_m_s2
    az = fz + gravity_m_s2
    if not az > 0.0:
        raise ValueError(f"eq. (4) needs f_z + g > 0 (upward thrust), got f_z + g = {az}")
    c, s = math.cos(yaw_d_rad), math.sin(yaw_d_rad)
    norm = math.sqrt(fx * fx + fy * fy + az * az)
    sin_roll = (fx * s - fy * c) / norm
    roll = math.asin(1.0 if sin_roll > 1.0 else -1.0 if sin_roll < -1.0 else sin_roll)
    pitch = math.atan((fx * c + fy * s) / az)
    return mass_kg * norm, roll, pitch


def accel_from_thrust_attitude(thrust_n: float, euler_rad: Sequence[float], mass_kg: float,
                               gravity_m_s2: float) -> Vec3:
    """Eq. (3): virtual input f [m/s^2; ENU] of thrust [N] at attitude (roll, pitch, yaw)."""
    roll, pitch, yaw = euler_rad
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    u = thrust_n / mass_kg
    return ((cr * sp * cy + sr * sy) * u, (cr * sp * sy - sr * cy) * u, cr * cp * u - gravity_m_s2)


# --------------------------------------------------------------------------- compiled fast path
#
# The same law, compiled, for callers that hold their data in preallocated arrays (the
# in-process simulator runs every agent of a tick in one numba call, see
# `companion.pilot.FormationPilot.step_rows`).  Operation order is that of the pure functions
# above, so both give the same floats (tests/companion/test_position_smc.py checks it).

(LAW_C1, LAW_C2, LAW_C3, LAW_ALPHA, LAW_LAM, LAW_RHO1, LAW_RHO2, LAW_K1_INIT, LAW_K2_INIT,
 LAW_SMOOTH_SIG, LAW_SIG_EPS, LAW_TANH_SIGN, LAW_SIGN_EPS, LAW_BOUNDED, LAW_LEAK, LAW_K1_MAX,
 LAW_K2_MAX, LAW_ANTI_WINDUP, LAW_MASS, LAW_G, LAW_DM_X, LAW_DM_Y, LAW_DM_Z, LAW_TAN_TILT,
 LAW_ACC_MIN, LAW_ACC_MAX, LAW_DEAD_ZONE) = range(27)
LAW_N_PARAMS = 27

# law memory row: integral (3), k1_hat (3), k2_hat (3)
MEM_INTEGRAL, MEM_K1, MEM_K2 = slice(0, 3), slice(3, 6), slice(6, 9)

# agent_law_kernel output row layout
(OUT_F, OUT_THRUST, OUT_ROLL, OUT_PITCH, OUT_YAW, OUT_SAT, OUT_S, OUT_GAINS, OUT_E, OUT_EDOT,
 OUT_TRACK, OUT_MSG_ACC) = (0, 3, 4, 5, 6, 7, 8, 11, 17, 20, 23, 26)
LAW_N_OUT = 29

# neighbour term row: w, pos (3), vel (3), acc (3), offset (3), offset_vel (3), offset_acc (3)
TERM_COLS = 19


_njit = njit


@_njit(cache=True)
def _sig_k(x, power):
    if x > 0.0:
        return x ** power
    if x < 0.0:
        return -((-x) ** power)
    return 0.0


@_njit(cache=True)
def agent_law_kernel(pos, vel, own_off, terms, n_terms, r, yaw_d, dt_s, mem, prm, out):
    """One agent's tick of (11)-(19) + eq. (4), in place: ``mem`` (9,) is advanced by ``dt_s``
    (unchanged for ``dt_s == 0``), ``out`` (LAW_N_OUT,) gets the command and diagnostics.

    ``pos``, ``vel`` (3,): own state; ``own_off`` (9,): own offset, its velocity and
    acceleration (zero for the leader); ``terms`` (>= n_terms, TERM_COLS): the neighbour terms
    (the leader: one term ``(1, r, r', r'', 0, 0, 0)``); ``r`` (3,) own reference (tracking
    diagnostic).  Returns 0, or 1 if eq. (4) is undefined (f_z + g <= 0).
    """
    px = pos[0]
    py = pos[1]
    pz = pos[2]
    vx = vel[0]
    vy = vel[1]
    vz = vel[2]
    ox = own_off[0]
    oy = own_off[1]
    oz = own_off[2]
    ovx = own_off[3]
    ovy = own_off[4]
    ovz = own_off[5]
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
        w = terms[j, 0]
        d += w
        sq_x += w * (terms[j, 1] - terms[j, 10])
        sq_y += w * (terms[j, 2] - terms[j, 11])
        sq_z += w * (terms[j, 3] - terms[j, 12])
        sv_x += w * (terms[j, 4] - terms[j, 13])
        sv_y += w * (terms[j, 5] - terms[j, 14])
        sv_z += w * (terms[j, 6] - terms[j, 15])
        sa_x += w * (terms[j, 7] - terms[j, 16])
        sa_y += w * (terms[j, 8] - terms[j, 17])
        sa_z += w * (terms[j, 9] - terms[j, 18])
    e0 = d * (px - ox) - sq_x
    e1 = d * (py - oy) - sq_y
    e2 = d * (pz - oz) - sq_z
    ed0 = d * (vx - ovx) - sv_x
    ed1 = d * (vy - ovy) - sv_y
    ed2 = d * (vz - ovz) - sv_z
    ff0 = own_off[6] + sa_x / d
    ff1 = own_off[7] + sa_y / d
    ff2 = own_off[8] + sa_z / d

    c1 = prm[LAW_C1]
    c2 = prm[LAW_C2]
    c3 = prm[LAW_C3]
    inv_c1d = 1.0 / (c1 * d)
    smooth = prm[LAW_SMOOTH_SIG] != 0.0
    tanh_sign = prm[LAW_TANH_SIGN] != 0.0
    alpha = prm[LAW_ALPHA]
    lam = prm[LAW_LAM]
    es = (e0, e1, e2)
    eds = (ed0, ed1, ed2)
    ffs = (ff0, ff1, ff2)
    vs = (vx, vy, vz)
    s_l = np.empty(3)
    sg_l = np.empty(3)
    f_l = np.empty(3)
    for k in range(3):
        e = es[k]
        ed = eds[k]
        if smooth:
            sg = sliding.sig_smooth(e, alpha, prm[LAW_SIG_EPS])
        else:
            sg = _sig_k(e, alpha)
        s = c1 * ed + c2 * e + c3 * mem[k]
        k1 = mem[3 + k]
        k2 = mem[6 + k]
        if tanh_sign:
            reach = k1 * s + k2 * abs(s) ** lam * math.tanh(s / prm[LAW_SIGN_EPS])
        else:
            reach = k1 * s + k2 * _sig_k(s, lam)
        f_l[k] = (prm[LAW_DM_X + k] * vs[k] + ffs[k] - (c2 * ed + c3 * sg + reach) * inv_c1d)
        s_l[k] = s
        sg_l[k] = sg
    # saturate_accel
    fx = f_l[0]
    fy = f_l[1]
    g = prm[LAW_G]
    az = f_l[2] + g
    saturated = False
    acc_min = prm[LAW_ACC_MIN]
    acc_max = prm[LAW_ACC_MAX]
    if az < acc_min:
        az = acc_min
        saturated = True
    elif az > acc_max:
        az = acc_max
        saturated = True
    h2 = fx * fx + fy * fy
    h_max = az * prm[LAW_TAN_TILT]
    rem2 = acc_max * acc_max - az * az
    if h_max * h_max > rem2:
        h_max = math.sqrt(rem2) if rem2 > 0.0 else 0.0
    if h2 > h_max * h_max:
        scale = h_max / math.sqrt(h2)
        fx *= scale
        fy *= scale
        saturated = True
    fz = az - g
    # diagnostics use the gains before the update
    for k in range(3):
        out[OUT_GAINS + 2 * k] = mem[3 + k]
        out[OUT_GAINS + 2 * k + 1] = mem[6 + k]
    if dt_s > 0.0:
        fs = (fx, fy, fz)
        anti = prm[LAW_ANTI_WINDUP] != 0.0
        bounded = prm[LAW_BOUNDED] != 0.0
        lam1 = lam + 1.0
        freeze_adapt = saturated and anti and bounded
        for k in range(3):
            sg = sg_l[k]
            if not (saturated and anti and (f_l[k] - fs[k]) * sg < 0.0):
                mem[k] = mem[k] + dt_s * sg
            a = sliding.dead_zone(abs(s_l[k]), prm[LAW_DEAD_ZONE])
            g1 = 0.0 if freeze_adapt else a * a
            g2 = 0.0 if freeze_adapt else a ** lam1
            if bounded:
                mem[3 + k] = sliding.adapt_gain(mem[3 + k], g1, prm[LAW_RHO1], dt_s,
                                                prm[LAW_LEAK], prm[LAW_K1_INIT],
                                                prm[LAW_K1_INIT], prm[LAW_K1_MAX])
                mem[6 + k] = sliding.adapt_gain(mem[6 + k], g2, prm[LAW_RHO2], dt_s,
                                                prm[LAW_LEAK], prm[LAW_K2_INIT],
                                                prm[LAW_K2_INIT], prm[LAW_K2_MAX])
            else:
                mem[3 + k] = mem[3 + k] + dt_s * prm[LAW_RHO1] * g1
                mem[6 + k] = mem[6 + k] + dt_s * prm[LAW_RHO2] * g2
    # eq. (4)
    if not az > 0.0:
        return 1
    c = math.cos(yaw_d)
    sn = math.sin(yaw_d)
    norm = math.sqrt(fx * fx + fy * fy + az * az)
    sin_roll = (fx * sn - fy * c) / norm
    if sin_roll > 1.0:
        sin_roll = 1.0
    elif sin_roll < -1.0:
        sin_roll = -1.0
    out[OUT_F] = fx
    out[OUT_F + 1] = fy
    out[OUT_F + 2] = fz
    out[OUT_THRUST] = prm[LAW_MASS] * norm
    out[OUT_ROLL] = math.asin(sin_roll)
    out[OUT_PITCH] = math.atan((fx * c + fy * sn) / az)
    out[OUT_YAW] = yaw_d
    out[OUT_SAT] = 1.0 if saturated else 0.0
    out[OUT_S] = s_l[0]
    out[OUT_S + 1] = s_l[1]
    out[OUT_S + 2] = s_l[2]
    out[OUT_E] = e0
    out[OUT_E + 1] = e1
    out[OUT_E + 2] = e2
    out[OUT_EDOT] = ed0
    out[OUT_EDOT + 1] = ed1
    out[OUT_EDOT + 2] = ed2
    out[OUT_TRACK] = px - r[0]
    out[OUT_TRACK + 1] = py - r[1]
    out[OUT_TRACK + 2] = pz - r[2]
    out[OUT_MSG_ACC] = fx - prm[LAW_DM_X] * vx
    out[OUT_MSG_ACC + 1] = fy - prm[LAW_DM_Y] * vy
    out[OUT_MSG_ACC + 2] = fz - prm[LAW_DM_Z] * vz
    return 0
