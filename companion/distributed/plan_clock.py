"""Plan time of one companion: mission time with the fleet's plan holds taken out.

A companion flies the plan at *plan time* ``tau``: mission time while the plan runs, stopped
while the fleet holds (a vehicle went silent, docs/deployment.md section 8).  A hold does not
stop the plan at once: the plan's rate ``s = d tau / dt`` ramps from 1 to 0 over ``ramp_s``
(and back to 1 on release), so the nominal path is flown time-scaled,

    v(t) = p'(tau) s,    a(t) = p''(tau) s^2 + p'(tau) ds/dt,

and a vehicle on a 1 m/s lane brakes at 1 m/s^2 over half a metre instead of being asked to
stop dead.  While the plan has never been held, ``tau`` is mission time to the last bit
(``t - 0.0``), so a flight without a hold flies the same floats as before this clock existed.
"""

from __future__ import annotations

import math

#: Time for the plan's rate to go from 1 to 0 (hold) or back (release) [s].
DEFAULT_RAMP_S = 1.0


class PlanClock:
    """Plan time ``tau`` from mission time ``t`` (module docstring)."""

    def __init__(self, ramp_s: float = DEFAULT_RAMP_S) -> None:
        if not (ramp_s > 0.0 and math.isfinite(ramp_s)):
            raise ValueError(f"ramp_s must be > 0 and finite, got {ramp_s}")
        self.ramp_s = float(ramp_s)
        self.offset_s = 0.0          # tau = t - offset while running at rate 1
        self.rate = 1.0              # s = d tau / dt
        self.target = 1.0            # 1 = run, 0 = hold
        self.held_since_s: float | None = None   # mission time of the last hold request
        self._t: float | None = None
        self._tau = 0.0

    @property
    def holding(self) -> bool:
        """True from a hold request until the release (braking, stopped)."""
        return self.target == 0.0

    @property
    def running(self) -> bool:
        """True while the plan runs at full rate (no hold, no ramp)."""
        return self.target == 1.0 and self.rate == 1.0

    def hold(self, t_s: float) -> None:
        """Ask the plan to stop (no effect while it holds already)."""
        if self.target != 0.0:
            self.target = 0.0
            self.held_since_s = float(t_s)

    def release(self) -> None:
        """Let the plan run again (no effect while it runs)."""
        self.target = 1.0
        self.held_since_s = None

    def sync(self, t_s: float, tau_s: float) -> None:
        """Set plan time to ``tau_s`` now (a follower's resync to the leader's progress).

        Only while running: a ramping or stopped clock is left alone.
        """
        if self.running:
            self.offset_s = float(t_s) - float(tau_s)
            self._t, self._tau = float(t_s), float(tau_s)

    def advance(self, t_s: float) -> tuple[float, float, float]:
        """Return ``(tau, s, ds/dt)`` at mission time ``t_s`` (never earlier than the last call)."""
        t = float(t_s)
        if self._t is None or self.running:
            self._t = t
            self._tau = t - self.offset_s
            return self._tau, 1.0, 0.0
        dt = max(0.0, t - self._t)
        self._t = t
        step = dt / self.ramp_s
        r0 = self.rate
        r1 = max(r0 - step, 0.0) if self.target == 0.0 else min(r0 + step, 1.0)
        # exact integral of the piecewise-linear rate: ramp part plus any constant part
        t_ramp = abs(r1 - r0) * self.ramp_s
        self._tau += 0.5 * (r0 + r1) * t_ramp + r1 * (dt - t_ramp)
        self.rate = r1
        rate_dot = 0.0 if r1 == self.target else (-1.0 if self.target == 0.0 else 1.0) / self.ramp_s
        if self.running:
            self.offset_s = t - self._tau
        return self._tau, self.rate, rate_dot


def time_scaled(nominal: tuple, rate: float, rate_dot: float) -> tuple:
    """Return the nominal ``(p, v, a)`` flown at plan rate ``rate`` (module docstring)."""
    p, v, a = nominal
    if rate == 1.0 and rate_dot == 0.0:
        return p, v, a
    vs = tuple(float(x) * rate for x in v)
    acc = tuple(float(x) * rate * rate + float(y) * rate_dot for x, y in zip(a, v))
    return p, vs, acc
