"""Artificial potential field (paper section IV.A, eqs. 6-10) with correct gradients.

All "forces" here are accelerations of a unit-mass virtual particle [m/s^2; ENU]; the paper
gives no units for k_a and k_r, and the field only shapes the *reference* (see `ApfShaper`),
so unit mass is the natural reading.

Potentials and forces (``xi`` = position, ``xi_d`` = goal, ``rho`` = distance from the
obstacle surface, ``rho0`` = that obstacle's influence distance):

* attractive, eq. (6)/(7): ``U_a = k_a/2 ||xi - xi_d||^2``, ``F_a = -k_a (xi - xi_d)``.
  The paper writes ``F_a = -k_a ||xi - xi_d||`` (a scalar: the direction vector is dropped).
* repulsive, eq. (8)/(9): ``U_r = k_r/2 (1/rho - 1/rho0)^2`` for ``rho <= rho0``, else 0;
  ``F_r = k_r (1/rho - 1/rho0) (1/rho^2) grad(rho)``, with ``grad(rho)`` the unit vector from
  the nearest surface point to the vehicle.  The paper's ``1/Pi^3 * Xi`` multiplies by the
  *goal* distance instead of the obstacle direction, and uses ``Pi_obs`` and ``Pi_0`` for
  the same influence distance.
* bounded near the surface: below ``rho_cap`` (solved per obstacle so that the force there
  equals ``max_repulsive_force``) the potential continues linearly, so the force stays an
  exact gradient but its magnitude never exceeds the cap (also inside the obstacle, where
  the signed distance is negative and the force still points outwards).
* vortex (not a gradient, not in the paper): ``F_v = k_v * s * gate * |F_r| * (e_z x grad rho)``,
  tangential to the obstacle, with a circulation sign ``s = +-1`` chosen once per encounter.
  It removes the head-on local minimum and the goal oscillation of the plain field.
* total, eq. (10): ``F_T = F_a + sum_k (F_r^k + F_v^k)``.

Obstacles are vertical cylinders standing on the ground.  They are packed into a float64
array ``(n, 6)`` with columns ``OBS_CX, OBS_CY, OBS_R, OBS_H, OBS_RHO0, OBS_RHO_CAP``
(see `pack_obstacles`) so that the numba kernels can use them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from companion.obstacle import Obstacle, cylinder_distance
from flightcore.jit import kernel

OBS_CX, OBS_CY, OBS_R, OBS_H, OBS_RHO0, OBS_RHO_CAP = range(6)
OBS_COLS = 6


@dataclass(frozen=True, slots=True)
class ApfParams:
    """Gains and limits of the field and of `ApfShaper`.

    Attributes
    ----------
    k_a : attraction gain [1/s^2], Table I: 3.
    k_r : repulsion gain [m^3/s^2 per unit of (1/m)^2 ...], Table I: 0.5.
    max_repulsive_force : cap on |F_r| per obstacle [m/s^2].
    k_vortex : tangential gain relative to |F_r| [-]; 0 disables the vortex.
    damping_ratio : of the shaper's deflection dynamics (stiffness k_a) [-].
    max_deflection_accel_m_s2 : bound on |Delta''| (3-D norm).
    max_deflection_speed_m_s : bound on |Delta'| (3-D norm).
    lookahead_s : the vortex is gated by the direction to ``nominal + lookahead*nominal_vel``.
    planning_margin_m : obstacles are inflated by this radius in the shaper (vehicle body +
        tracking error), so the reference keeps this much more clearance than the field's
        equilibrium; the influence distance is still measured from the real surface.
    prediction_s : the shaper evaluates the field at ``r + prediction_s * r'`` (anticipation).
    """

    k_a: float = 3.0
    k_r: float = 0.5
    max_repulsive_force: float = 8.0
    k_vortex: float = 1.0
    damping_ratio: float = 1.0
    max_deflection_accel_m_s2: float = 1.5
    max_deflection_speed_m_s: float = 1.0
    lookahead_s: float = 1.0
    planning_margin_m: float = 0.3
    prediction_s: float = 0.4

    def __post_init__(self) -> None:
        for name in ("k_a", "k_r", "max_repulsive_force", "damping_ratio",
                     "max_deflection_accel_m_s2", "max_deflection_speed_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"ApfParams.{name} must be finite and > 0, got {v!r}")
        for name in ("k_vortex", "lookahead_s", "planning_margin_m", "prediction_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ApfParams.{name} must be finite and >= 0, got {v!r}")


# --------------------------------------------------------------------------- packing


def cap_distance_m(k_r: float, rho0_m: float, max_force: float) -> float:
    """Distance below which eq. (9)'s magnitude would exceed ``max_force`` (bisection)."""
    def mag(rho: float) -> float:
        return k_r * (1.0 / rho - 1.0 / rho0_m) / (rho * rho)

    lo, hi = 1e-9, rho0_m  # mag(lo) huge, mag(hi) = 0; mag is strictly decreasing
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mag(mid) > max_force:
            lo = mid
        else:
            hi = mid
    return hi


def pack_obstacles(obstacles: Iterable[Obstacle], params: ApfParams,
                   inflate_m: float = 0.0) -> np.ndarray:
    """Pack cylinders into the ``(n, 6)`` kernel array.

    ``inflate_m`` adds to the radius (the shaper passes ``params.planning_margin_m``) and
    subtracts from the influence distance, so the zone of influence stays where the mission
    put it.  Raises ValueError for non-positive or non-finite sizes.
    """
    rows = []
    for i, ob in enumerate(obstacles):
        cx, cy = (float(v) for v in np.asarray(ob.center_enu_m, dtype=float).reshape(2))
        r, h, rho0 = float(ob.radius_m), float(ob.height_m), float(ob.influence_distance_m)
        vals = (cx, cy, r, h, rho0)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"obstacle {i}: non-finite value in {vals}")
        if r <= 0.0 or h <= 0.0 or rho0 <= 0.0:
            raise ValueError(f"obstacle {i}: radius_m, height_m, influence_distance_m must be"
                             f" > 0, got {r}, {h}, {rho0}")
        if rho0 <= inflate_m:
            raise ValueError(f"obstacle {i}: influence_distance_m={rho0} must exceed the "
                             f"planning margin {inflate_m}")
        rho0_eff = rho0 - inflate_m
        rows.append((cx, cy, r + inflate_m, h + inflate_m, rho0_eff,
                     cap_distance_m(params.k_r, rho0_eff, params.max_repulsive_force)))
    return np.array(rows, dtype=np.float64).reshape(-1, OBS_COLS)


# --------------------------------------------------------------------------- kernels


@kernel
def repulsive_magnitude(rho: float, k_r: float, rho0: float, rho_cap: float
                        ) -> tuple[float, float]:
    """(potential, force magnitude = -dU/drho) of eq. (8) with the linear cap below rho_cap."""
    if rho >= rho0:
        return 0.0, 0.0
    if rho >= rho_cap:
        a = 1.0 / rho - 1.0 / rho0
        return 0.5 * k_r * a * a, k_r * a / (rho * rho)
    ac = 1.0 / rho_cap - 1.0 / rho0
    fc = k_r * ac / (rho_cap * rho_cap)
    return 0.5 * k_r * ac * ac + fc * (rho_cap - rho), fc


@kernel
def _field_kernel(px: float, py: float, pz: float, obs: np.ndarray, k_r: float,
                  k_v: float, signs: np.ndarray, hx: float, hy: float, use_gate: bool,
                  out: np.ndarray) -> float:
    """Sum repulsive (out[0:3]) and vortex (out[3:6]) forces; out[6] = min clearance.

    Returns the total repulsive potential.  ``signs[k]`` = circulation sign per obstacle
    (0 disables its vortex).  The gate is ``max(0, -(h . grad_xy))`` for a unit heading h.
    """
    for j in range(6):
        out[j] = 0.0
    out[6] = 1e300
    u_tot = 0.0
    for k in range(obs.shape[0]):
        rho, gx, gy, gz = cylinder_distance(px, py, pz, obs[k, 0], obs[k, 1], obs[k, 2],
                                            obs[k, 3])
        if rho < out[6]:
            out[6] = rho
        u, f = repulsive_magnitude(rho, k_r, obs[k, 4], obs[k, 5])
        if f == 0.0:
            continue
        u_tot += u
        out[0] += f * gx
        out[1] += f * gy
        out[2] += f * gz
        s = signs[k]
        if k_v > 0.0 and s != 0.0:
            gate = 1.0
            if use_gate:
                gate = -(hx * gx + hy * gy)
                if gate < 0.0:
                    gate = 0.0
            c = k_v * s * gate * f
            out[3] += -c * gy  # e_z x grad = (-gy, gx, 0)
            out[4] += c * gx
    return u_tot


# --------------------------------------------------------------------------- pure API


def attractive_potential(pos_enu_m: np.ndarray, goal_enu_m: np.ndarray, k_a: float) -> float:
    """Eq. (6): ``k_a/2 ||xi - xi_d||^2``."""
    e = np.asarray(pos_enu_m, float) - np.asarray(goal_enu_m, float)
    return 0.5 * k_a * float(e @ e)


def attractive_force(pos_enu_m: np.ndarray, goal_enu_m: np.ndarray, k_a: float) -> np.ndarray:
    """Eq. (7) corrected: ``-k_a (xi - xi_d)`` [m/s^2; ENU] (the paper drops the direction)."""
    return -k_a * (np.asarray(pos_enu_m, float) - np.asarray(goal_enu_m, float))


def _run_field(pos_enu_m, obstacles, k_r, k_v=0.0, signs=None, heading_xy=None):
    p = np.asarray(pos_enu_m, dtype=np.float64).reshape(3)
    obs = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, OBS_COLS)
    sg = np.zeros(obs.shape[0]) if signs is None else np.asarray(signs, np.float64)
    if heading_xy is None:
        hx, hy, gate = 0.0, 0.0, False
    else:
        hx, hy = (float(v) for v in heading_xy)
        n = math.hypot(hx, hy)
        hx, hy, gate = (hx / n, hy / n, True) if n > 0 else (0.0, 0.0, True)
    out = np.empty(7)
    u = _field_kernel(p[0], p[1], p[2], obs, k_r, k_v, sg, hx, hy, gate, out)
    return u, out


def repulsive_potential(pos_enu_m: np.ndarray, obstacles: np.ndarray, k_r: float) -> float:
    """Eq. (8) summed over packed obstacles (with the linear continuation below rho_cap)."""
    return _run_field(pos_enu_m, obstacles, k_r)[0]


def repulsive_force(pos_enu_m: np.ndarray, obstacles: np.ndarray, k_r: float) -> np.ndarray:
    """Eq. (9) corrected, summed: ``k_r (1/rho - 1/rho0) rho^-2 grad(rho)`` [m/s^2; ENU]."""
    return _run_field(pos_enu_m, obstacles, k_r)[1][0:3].copy()


def vortex_force(pos_enu_m: np.ndarray, obstacles: np.ndarray, k_r: float, k_vortex: float,
                 signs: np.ndarray, heading_xy: np.ndarray | None = None) -> np.ndarray:
    """Tangential term ``k_v s gate |F_r| (e_z x grad rho)`` summed [m/s^2; ENU].

    ``heading_xy=None`` means gate = 1 (always on).
    """
    return _run_field(pos_enu_m, obstacles, k_r, k_vortex, signs, heading_xy)[1][3:6].copy()


def surface_clearance_m(pos_enu_m: np.ndarray, obstacles: np.ndarray) -> float:
    """Smallest signed distance from ``pos`` to the packed obstacles' surfaces [m] (inf if none)."""
    obs = np.asarray(obstacles, np.float64).reshape(-1, OBS_COLS)
    if obs.shape[0] == 0:
        return math.inf
    return _run_field(pos_enu_m, obs, 1.0)[1][6]


def vortex_sign(travel_xy: np.ndarray, side_xy: np.ndarray) -> float:
    """Return the circulation sign that passes the obstacle on the side ``side_xy`` points to.

    The vehicle travels along ``travel_xy``.  +1 (counter-clockwise seen from above, obstacle on
    the vehicle's left) when ``side_xy`` is to the right of the travel direction, else -1.
    """
    cz = float(travel_xy[0]) * float(side_xy[1]) - float(travel_xy[1]) * float(side_xy[0])
    return 1.0 if cz < 0.0 else -1.0


# --------------------------------------------------------------------------- shaper

# params vector layout for the shaper kernel
_P_KA, _P_KR, _P_KV, _P_DAMP, _P_AMAX, _P_VMAX, _P_LOOK, _P_MARGIN, _P_PRED = range(9)


@kernel
def _shaper_kernel(x: np.ndarray, signs: np.ndarray, dt: float, nom: np.ndarray,
                   obs: np.ndarray, prm: np.ndarray, side_x: float, side_y: float,
                   out: np.ndarray) -> None:
    """One step of the deflection dynamics; see `ApfShaper`.

    x = [Delta (3), Delta' (3)] at the previous time, nom = [pos, vel, acc] at the new time.
    Writes out = [Delta, Delta', Delta'', real-surface clearance of r, r, r', r''] (19) and
    updates signs in place.
    """
    k_a = prm[_P_KA]
    k_r = prm[_P_KR]
    k_v = prm[_P_KV]
    # the field is evaluated at the reference predicted prm[_P_PRED] seconds ahead (velocity
    # anticipation): the avoidance starts earlier and needs less lateral acceleration
    tp = prm[_P_PRED]
    rx = nom[0] + x[0] + tp * (nom[3] + x[3])
    ry = nom[1] + x[1] + tp * (nom[4] + x[4])
    rz = nom[2] + x[2] + tp * (nom[5] + x[5])
    # direction the reference wants to go: towards a point ahead of the nominal goal
    hx = -x[0] + prm[_P_LOOK] * nom[3]
    hy = -x[1] + prm[_P_LOOK] * nom[4]
    hn = math.sqrt(hx * hx + hy * hy)
    if hn > 1e-9:
        hx /= hn
        hy /= hn
    else:
        hx = 0.0
        hy = 0.0
    # travel direction used to latch the circulation sign
    tx = nom[3]
    ty = nom[4]
    if tx * tx + ty * ty < 0.05 * 0.05:
        tx = hx
        ty = hy
    side_n = side_x * side_x + side_y * side_y
    frx = 0.0
    fry = 0.0
    frz = 0.0
    clearance = 1e300
    for k in range(obs.shape[0]):
        rho, gx, gy, gz = cylinder_distance(rx, ry, rz, obs[k, 0], obs[k, 1], obs[k, 2],
                                            obs[k, 3])
        if rho < clearance:
            clearance = rho
        if rho >= obs[k, 4]:
            signs[k] = 0.0
            continue
        if signs[k] == 0.0:
            if side_n > 0.0:
                cz = tx * side_y - ty * side_x
                signs[k] = 1.0 if cz < 0.0 else -1.0
            else:
                cz = tx * (obs[k, 1] - ry) - ty * (obs[k, 0] - rx)
                signs[k] = 1.0 if cz >= 0.0 else -1.0
        u, f = repulsive_magnitude(rho, k_r, obs[k, 4], obs[k, 5])
        frx += f * gx
        fry += f * gy
        frz += f * gz
        gate = -(hx * gx + hy * gy)
        if gate > 0.0 and k_v > 0.0:
            c = k_v * signs[k] * gate * f
            frx += -c * gy
            fry += c * gx
    c_d = 2.0 * prm[_P_DAMP] * math.sqrt(k_a)
    ax = -k_a * x[0] - c_d * x[3] + frx
    ay = -k_a * x[1] - c_d * x[4] + fry
    az = -k_a * x[2] - c_d * x[5] + frz
    an = math.sqrt(ax * ax + ay * ay + az * az)
    if an > prm[_P_AMAX]:
        s = prm[_P_AMAX] / an
        ax *= s
        ay *= s
        az *= s
    vx = x[3] + ax * dt
    vy = x[4] + ay * dt
    vz = x[5] + az * dt
    vn = math.sqrt(vx * vx + vy * vy + vz * vz)
    if vn > prm[_P_VMAX]:
        s = prm[_P_VMAX] / vn
        vx *= s
        vy *= s
        vz *= s
    out[0] = x[0] + vx * dt
    out[1] = x[1] + vy * dt
    out[2] = x[2] + vz * dt
    out[3] = vx
    out[4] = vy
    out[5] = vz
    out[6] = ax
    out[7] = ay
    out[8] = az
    # clearance of the new reference from the real (non-inflated) surfaces
    clearance = 1e300
    for k in range(obs.shape[0]):
        rho, gx, gy, gz = cylinder_distance(nom[0] + out[0], nom[1] + out[1], nom[2] + out[2],
                                            obs[k, 0], obs[k, 1], obs[k, 2], obs[k, 3])
        if rho < clearance:
            clearance = rho
    out[9] = clearance + prm[_P_MARGIN]
    for j in range(9):
        out[10 + j] = nom[j] + out[j]


@dataclass(frozen=True, slots=True)
class ShaperState:
    """Memory of one agent's `ApfShaper` (treat the arrays as read-only).

    Attributes
    ----------
    t_s : time of the last step [s].
    delta_pos_enu_m : (3,) deflection Delta = r - nominal [m; ENU].
    delta_vel_enu_m_s : (3,) Delta' [m/s; ENU].
    vortex_signs : (n_obstacles,) latched circulation sign per obstacle (0 = not inside its
        influence zone).
    """

    t_s: float
    delta_pos_enu_m: np.ndarray
    delta_vel_enu_m_s: np.ndarray
    vortex_signs: np.ndarray


@dataclass(frozen=True, slots=True)
class ShapedReference:
    """Output of one `ApfShaper.step` at time ``t_s``.

    ``pos/vel/acc`` = nominal + Delta; ``delta_*`` = Delta and its derivatives [m, m/s, m/s^2;
    ENU]; ``clearance_m`` = signed distance of the reference from the nearest real obstacle
    surface [m] (inf without obstacles).
    """

    t_s: float
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    acc_enu_m_s2: np.ndarray
    delta_pos_enu_m: np.ndarray
    delta_vel_enu_m_s: np.ndarray
    delta_acc_enu_m_s2: np.ndarray
    clearance_m: float


class ApfShaper:
    """Per-agent obstacle-avoiding reference generator (immutable configuration).

    The reference ``r = nominal + Delta`` is a unit-mass particle moving in the total field
    of eq. (10) whose attractive goal is the agent's moving nominal point, with critical
    damping, the nominal acceleration as feed-forward and bounds on the deflection:

        Delta'' = sat_amax( -k_a Delta - 2 zeta sqrt(k_a) Delta' + sum_k F_r^k(r) + F_v^k(r) )
        |Delta'| <= vmax,   semi-implicit Euler over the step.

    Without obstacles in range Delta decays to (and stays exactly at) zero, so r == nominal.
    Velocity is continuous and acceleration bounded by construction; the cap on F_r and the
    saturation bound it near obstacles.  Obstacles are inflated by ``planning_margin_m``.

    Circulation side (vortex sign), latched when the reference enters an obstacle's zone:
    with a nonzero ``side_hint_xy`` (a follower: its offset from the formation centre) the
    agent passes on that side, away from the leader; without (the leader) it passes on the
    side it is already on (ties: obstacle kept on the left, i.e. pass on the right).
    """

    def __init__(self, obstacles: Iterable[Obstacle], params: ApfParams = ApfParams(),
                 side_hint_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        self.params = params
        self.obstacles = pack_obstacles(obstacles, params, inflate_m=params.planning_margin_m)
        self.side_hint_xy = (float(side_hint_xy[0]), float(side_hint_xy[1]))
        self._prm = np.array([params.k_a, params.k_r, params.k_vortex, params.damping_ratio,
                              params.max_deflection_accel_m_s2, params.max_deflection_speed_m_s,
                              params.lookahead_s, params.planning_margin_m,
                              params.prediction_s])

    def initial_state(self, t_s: float = 0.0) -> ShaperState:
        """Zero deflection at ``t_s``."""
        return ShaperState(float(t_s), np.zeros(3), np.zeros(3),
                           np.zeros(self.obstacles.shape[0]))

    def step(self, state: ShaperState, t_s: float, nominal_pos_enu_m, nominal_vel_enu_m_s,
             nominal_acc_enu_m_s2) -> tuple[ShaperState, ShapedReference]:
        """Advance from ``state.t_s`` to ``t_s`` (the nominal is sampled at ``t_s``).

        Pure: ``state`` is not modified.  ``t_s < state.t_s`` raises ValueError; a zero step
        returns the same deflection.
        """
        dt = float(t_s) - state.t_s
        if not dt >= 0.0:
            raise ValueError(f"ApfShaper.step: time went backwards ({state.t_s} -> {t_s})")
        nom = np.empty(9)
        nom[0:3] = nominal_pos_enu_m
        nom[3:6] = nominal_vel_enu_m_s
        nom[6:9] = nominal_acc_enu_m_s2
        x = np.empty(6)
        x[0:3] = state.delta_pos_enu_m
        x[3:6] = state.delta_vel_enu_m_s
        signs = state.vortex_signs.copy()
        out = np.empty(19)
        _shaper_kernel(x, signs, dt, nom, self.obstacles, self._prm, self.side_hint_xy[0],
                       self.side_hint_xy[1], out)
        t = float(t_s)
        new = ShaperState(t, out[0:3], out[3:6], signs)
        ref = ShapedReference(t, out[10:13], out[13:16], out[16:19], out[0:3], out[3:6],
                              out[6:9], float(out[9]) if self.obstacles.shape[0] else math.inf)
        return new, ref
