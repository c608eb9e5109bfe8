"""Position AIFTSMC of the paper, eqs. (11)-(19), and the thrust/attitude map of eq. (4).

Pure functions, no I/O, no clock: ``position_control(t_s, dt_s, err, memory, params) ->
(f_virtual, memory', diagnostics)``.  Vectors are ``tuple[float, float, float]`` in ENU
(any length-3 sequence is accepted as input).  The law itself is written once, as the numba
kernels of :mod:`companion.formation.position_law`; the functions here are its object API
and run the kernels' pure-Python originals (``py_func``) on Python floats.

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

from companion.formation.position_law import (
    consensus_kernel,
    eq4_kernel,
    position_law_kernel,
    saturate_kernel,
)

Vec3 = tuple[float, float, float]
SigMode = Literal["literal", "smooth"]
SignMode = Literal["literal", "tanh"]
AdaptiveMode = Literal["bounded", "paper"]

# The object API runs the kernels' pure-Python originals: one implementation of the law
# (companion.formation.position_law), called from Python without array conversions.
_consensus = consensus_kernel.py_func
_position_law = position_law_kernel.py_func
_saturate = saturate_kernel.py_func
_eq4 = eq4_kernel.py_func

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


def vec3(v: Sequence[float]) -> Vec3:
    """Convert a length-3 sequence (tuple, list, ndarray) to a tuple of Python floats."""
    if type(v) is tuple and len(v) == 3:
        return v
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
    _kernel_row: tuple[float, ...] = field(init=False, repr=False, compare=False)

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
        dm = self._drag_over_m
        put(self, "_kernel_row", (
            self.c1, self.c2, self.c3, self.alpha, self.lam, self.rho1, self.rho2,
            self.k1_init, self.k2_init, float(self._smooth_sig), self.sig_eps_m,
            float(self._tanh_sign), self.sign_eps_m_s, float(self._bounded), self.leak_per_s,
            self.k1_max, self.k2_max, float(self.anti_windup), self.mass_kg, self.gravity_m_s2,
            dm[0], dm[1], dm[2], self._tan_tilt, self._acc_min, self._acc_max,
            self.adapt_dead_zone_m_s))

    @classmethod
    def paper_literal(cls, **overrides: object) -> PositionSmcParams:
        """Table I as printed (lambda = 1.2), literal sig/sign, unbounded adaptive law (17)."""
        kw: dict[str, object] = dict(lam=1.2, sig_mode="literal", sign_mode="literal",
                                     adaptive_mode="paper")
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]

    def kernel_array(self) -> np.ndarray:
        """Pack the parameters for the law kernels (layout ``position_law.LAW_*``)."""
        return np.array(self._kernel_row, dtype=np.float64)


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
    rows = [(w, *p, *v, *a, *o, *ov, *oa) for w, p, v, a, o, ov, oa in terms]
    own_off = (*offset_enu_m, *offset_vel_enu_m_s, *offset_acc_enu_m_s2)
    vel = vec3(vel_enu_m_s)
    e, ed, ff, d = _consensus(vec3(pos_enu_m), vel, own_off, rows, len(rows))
    if not d > 0.0:
        raise ValueError("consensus_error: the weights of the neighbour terms must sum to > 0")
    return ConsensusError(e, ed, ff, vel, d)


def position_control(t_s: float, dt_s: float, err: ConsensusError, memory: PositionSmcMemory,
                     params: PositionSmcParams
                     ) -> tuple[Vec3, PositionSmcMemory, PositionSmcDiagnostics]:
    """One step of (13), (16)-(19): virtual acceleration f [m/s^2; ENU], saturated.

    ``dt_s`` is the time since the previous call; the returned memory is advanced by it
    (explicit Euler, using this call's s and sig(e)); ``dt_s = 0`` returns ``memory`` unchanged
    (first call).  ``t_s`` is not used by the law (it is time invariant); it is part of the
    control-law signature.  Returns ``(f_sat, memory', diagnostics)``.
    """
    if dt_s < 0.0:
        raise ValueError(f"position_control: dt_s must be >= 0, got {dt_s}")
    mem = (*memory.integral, *memory.k1_hat, *memory.k2_hat)
    f, _, saturated, s, f_unsat, mem2 = _position_law(
        err.e_enu_m, err.e_dot_enu_m_s, err.acc_ff_enu_m_s2, err.vel_enu_m_s, err.weight_sum,
        dt_s, mem, params._kernel_row)
    if dt_s > 0.0:
        memory = memory_from_row(mem2)
    return f, memory, PositionSmcDiagnostics(s, f_unsat, saturated)


def memory_from_row(mem: Sequence[float]) -> PositionSmcMemory:
    """Unpack the law memory of a row ``(integral (3), k1_hat (3), k2_hat (3))`` (``MEM_*``)."""
    return PositionSmcMemory((mem[0], mem[1], mem[2]), (mem[3], mem[4], mem[5]),
                             (mem[6], mem[7], mem[8]))


def saturate_accel(f_enu_m_s2: Vec3, params: PositionSmcParams) -> tuple[Vec3, bool]:
    """Limit the virtual acceleration like an autopilot; returns ``(f_sat, saturated)``.

    Vertical first: the specific thrust along z, ``f_z + g``, is clamped to
    ``[thrust_min_n, thrust_max_n] / m`` (so eq. (4) is always defined, ``f_z + g > 0``).  The
    horizontal part is then scaled down (direction kept) to the smaller of the tilt limit
    ``(f_z + g) tan(max_tilt)`` and what the remaining thrust allows,
    ``sqrt((T_max/m)^2 - (f_z + g)^2)``.
    """
    p = params
    fx, fy, fz = vec3(f_enu_m_s2)
    g = p.gravity_m_s2
    fx, fy, az, saturated = _saturate(fx, fy, fz, g, p._acc_min, p._acc_max, p._tan_tilt)
    return (fx, fy, az - g), saturated


def thrust_attitude_from_accel(f_enu_m_s2: Vec3, yaw_d_rad: float, mass_kg: float,
                               gravity_m_s2: float) -> tuple[float, float, float]:
    """Eq. (4): collective thrust [N] and desired roll, pitch [rad] from the virtual input f.

    ENU/FLU, ``R_body2enu = Rz(psi) Ry(theta) Rx(phi)``: at yaw 0 a positive pitch (nose down)
    accelerates towards +x and a positive roll towards -y (eq. 1: ``a_y = -sin(phi) u/m``).
    Exact inverse of eq. (3) for ``f_z + g > 0`` (guaranteed after :func:`saturate_accel`).
    """
    fx, fy, fz = vec3(f_enu_m_s2)
    az = fz + gravity_m_s2
    if not az > 0.0:
        raise ValueError(f"eq. (4) needs f_z + g > 0 (upward thrust), got f_z + g = {az}")
    return _eq4(fx, fy, az, float(yaw_d_rad), mass_kg)


def accel_from_thrust_attitude(thrust_n: float, euler_rad: Sequence[float], mass_kg: float,
                               gravity_m_s2: float) -> Vec3:
    """Eq. (3): virtual input f [m/s^2; ENU] of thrust [N] at attitude (roll, pitch, yaw)."""
    roll, pitch, yaw = euler_rad
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    u = thrust_n / mass_kg
    return ((cr * sp * cy + sr * sy) * u, (cr * sp * sy - sr * cy) * u, cr * cp * u - gravity_m_s2)
