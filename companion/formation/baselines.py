"""Baseline position laws selectable with ``control.law`` (docs/campaign.md).

All of them are compared on the same mission, plant, guidance and formation references:

* ``aiftsmc`` (default): the paper's adaptive integral fast terminal SMC, unchanged.
* ``linear_smc``: the same sliding surface and reaching law with the nonlinear and adaptive
  parts removed: ``s = c1 e' + c2 e + c3 I`` with ``I' = e`` (alpha = 1, linear integral),
  reaching ``k1 s + k2 tanh(s / eps)`` (lambda = 0: a constant switching gain inside a
  boundary layer) and fixed gains (rho1 = rho2 = 0).  Gains: the AIFTSMC's own c1, c2, c3 and
  its initial k1, k2, so the difference between the two is exactly what the fractional powers
  and the adaptation buy.
* ``pid``: a textbook cascaded position-P / velocity-PI controller with acceleration
  feed-forward, ``a = a_ref + Kv (v_ref + Kp e_p - v) + Ki int(v_sp - v)``.  Written on the
  position error it is a PID with ``Kd = Kv``, ``Kp' = Kv Kp + Ki`` and ``Ki' = Ki Kp``; its
  characteristic polynomial ``s^3 + Kd s^2 + Kp' s + Ki'`` factors as
  ``(s + k1)(s^2 + c2 s + c3)``, which is the linear sliding law above with ``k2 = 0``.  So it
  runs in the same compiled kernel (same saturation, eq. 4, conditional integration) with
  ``k1, c2, c3`` from that factorisation: the same closed loop, not an approximation.
* ``px4_position``: the companion does not compute thrust/attitude; it hands each vehicle's
  formation reference (position, velocity, acceleration feed-forward) to PX4's own position
  controller (``sim_bridge/autopilot/px4_position.py``).

Pure functions, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.mission.schema import LAWS


@dataclass(frozen=True, slots=True)
class CascadedPidGains:
    """Cascaded position-P / velocity-PI gains (same on x, y, z).

    Chosen, not taken from a source: the outer loop at 1 /s, the velocity loop three times
    faster (3 /s) so the cascade separates, and a velocity integral of 1 /s^2 that removes a
    steady drag or wind offset within a few seconds.  Poles: -0.32, -1.34 +- 1.14j.
    """

    pos_p_1_s: float = 1.0
    vel_p_1_s: float = 3.0
    vel_i_1_s2: float = 1.0


LINEAR_SMC_EPS_M_S = 0.02       # boundary layer of tanh(s / eps), the AIFTSMC's sign_eps


def pid_as_sliding(g: CascadedPidGains) -> tuple[float, float, float]:
    """``(k1, c2, c3)`` with ``(s + k1)(s^2 + c2 s + c3)`` equal to the cascade's polynomial.

    ``k1`` is the real root's magnitude; a stable cascade (all gains > 0) always has one.
    """
    kd = g.vel_p_1_s
    kp = g.vel_p_1_s * g.pos_p_1_s + g.vel_i_1_s2
    ki = g.vel_i_1_s2 * g.pos_p_1_s
    roots = np.roots([1.0, kd, kp, ki])
    real = sorted(float(r.real) for r in roots if abs(r.imag) < 1e-9)
    if not real or real[-1] >= 0.0:
        raise ValueError(f"cascaded PID {g} is not stable (roots {roots})")
    k1 = -real[-1]                      # the slowest real pole
    c2 = kd - k1
    c3 = ki / k1
    if not (c2 > 0.0 and c3 > 0.0):
        raise ValueError(f"cascaded PID {g}: factorisation gave c2={c2}, c3={c3}")
    return k1, c2, c3


def law_params_kwargs(law: str, aiftsmc_kwargs: dict[str, Any],
                      pid: CascadedPidGains = CascadedPidGains()) -> dict[str, Any]:
    """``PositionSmcParams`` keyword arguments of ``law`` from the mission's AIFTSMC ones.

    Vehicle limits (mass, drag, tilt, thrust range) are kept; ``px4_position`` keeps the
    AIFTSMC (the companion's law then only produces diagnostics, PX4 flies the vehicle).
    """
    if law not in LAWS:
        raise ValueError(f"control.law: must be one of {', '.join(LAWS)} (got {law!r})")
    kw = dict(aiftsmc_kwargs)
    if law in ("aiftsmc", "px4_position"):
        return kw
    fixed = dict(alpha=1.0, sig_mode="literal", lam=0.0, sign_mode="tanh",
                 sign_eps_m_s=LINEAR_SMC_EPS_M_S, rho1=0.0, rho2=0.0, adaptive_mode="bounded",
                 leak_per_s=0.0, adapt_dead_zone_m_s=0.0)
    kw.update(fixed)
    if law == "pid":
        k1, c2, c3 = pid_as_sliding(pid)
        kw.update(c1=1.0, c2=c2, c3=c3, k1_init=k1, k2_init=0.0)
    kw["k1_max"] = max(kw["k1_max"], kw["k1_init"])
    kw["k2_max"] = max(kw["k2_max"], kw["k2_init"])
    return kw
