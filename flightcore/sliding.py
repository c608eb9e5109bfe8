"""Sliding-mode building blocks shared by the position and attitude AIFTSMC laws.

All functions are scalar, pure and compiled with numba so that they can run inside the
1 kHz plant kernel as well as in the companion's control loop.
"""

from __future__ import annotations

from flightcore.jit import kernel


@kernel
def sig(x: float, power: float) -> float:
    """Return ``|x|**power * sign(x)``, the paper's ``|e|^alpha sgn(e)``.

    The slope at 0 is infinite if power < 1.
    """
    if x > 0.0:
        return x ** power
    if x < 0.0:
        return -((-x) ** power)
    return 0.0


@kernel
def sig_smooth(x: float, power: float, eps: float) -> float:
    """C1 replacement for :func:`sig`: ``x * (x^2 + eps^2)^((power-1)/2)``.

    Equal to ``sig`` to within a factor (1 + eps^2/x^2)^((power-1)/2) for |x| >> eps, and
    linear with finite slope ``eps**(power-1)`` near zero, which removes the chattering that
    the infinite slope of ``sig`` causes once errors are millimetres.  ``eps <= 0`` gives ``sig``.
    """
    if eps <= 0.0:
        return sig(x, power)
    return x * (x * x + eps * eps) ** ((power - 1.0) / 2.0)


@kernel
def adapt_gain(k_hat: float, growth: float, rho: float, dt_s: float, leak_per_s: float,
               k_nominal: float, k_min: float, k_max: float) -> float:
    """Return the adaptive gain advanced one explicit-Euler step.

    The law is ``k_hat' = rho*growth - leak*(k_hat - k_nominal)``.

    ``growth`` is ``|s|^2`` or ``|s|^(lambda+1)``.  With ``leak_per_s = 0`` and
    ``k_max = inf`` this is the paper's law (17)/(29), which can only increase; the leakage
    (sigma-modification) and the projection onto [k_min, k_max] keep it bounded under a
    persistent disturbance.
    """
    k_new = k_hat + dt_s * (rho * growth - leak_per_s * (k_hat - k_nominal))
    if k_new < k_min:
        return k_min
    if k_new > k_max:
        return k_max
    return k_new


@kernel
def dead_zone(a: float, width: float) -> float:
    """``max(a - width, 0)`` for ``a >= 0``: the part of ``|s|`` above the noise level."""
    d = a - width
    return d if d > 0.0 else 0.0
