"""Make the autopilot's velocity estimate agree with its position estimate.

PX4's EKF2 corrects its position and velocity outputs separately, so over a second or more
the reported velocity is not the derivative of the reported position: in the field160 flights
on real PX4 SIH the 1 s averages of d(position)/dt and velocity differ by 0.11-0.19 m/s (std,
per axis).  The position law reads ``e' = v - v_ref`` and ``e = p - p_ref``; with a velocity
bias ``b`` it settles at ``e ~ -b (c2 + k1) / (c2 k1)``, about 0.2 m here, and the followers'
consensus errors add up the biases of their neighbours.

`VelocityBlend` is a second-order complementary filter per axis: a filtered position ``p_f``
driven by ``v + b`` and pulled towards the measured position, where ``b`` integrates the
position mismatch.  The output ``v + b`` keeps the reported velocity above ``omega`` (no lag
added) and follows d(position)/dt below it, so the position estimate the law tracks and the
velocity it damps with are one consistent signal.  ``omega = 0`` switches it off (output = v).
"""

from __future__ import annotations

import math

import numpy as np

from flightcore.jit import kernel

DAMPING = 0.8
# a gap longer than this (telemetry lost, vehicle rebooted) restarts the filter
MAX_GAP_S = 0.5


@kernel
def _blend_kernel(t, pos, vel, p, b, out, t_last, gain_e, omega2):
    """One update of every row in place (``gain_e = 2 damping omega``, ``omega2 = omega^2``).

    Compiled because `companion sim` calls it every tick (as numpy code it took a third of
    the tick); the operations and their order are those of the numpy version it replaced.
    """
    for i in range(p.shape[0]):
        dt = t[i] - t_last[i]
        fresh = not (dt > 0.0)                             # first sample, or NaN
        # a long gap, or time that went back by more than one (the vehicle rebooted: its
        # time_boot_ms restarted) -- a reordered sample a little older is only ignored
        if (fresh and math.isnan(t_last[i])) or dt > MAX_GAP_S or dt < -MAX_GAP_S:
            for k in range(3):
                p[i, k] = pos[i, k]
                b[i, k] = 0.0
                out[i, k] = vel[i, k]
            t_last[i] = t[i]
        elif dt > 0.0:
            h = dt
            for k in range(3):
                e = pos[i, k] - p[i, k]
                v = vel[i, k]
                pk = p[i, k]
                bk = b[i, k]
                p[i, k] = pk + h * (v + bk) + gain_e * h * e
                b[i, k] = bk + omega2 * h * e
                out[i, k] = v + b[i, k]
            t_last[i] = t[i]


@kernel
def _blend_rows_kernel(t_s, rows, out, t_now, p, b, blended, t_last, gain_e, omega2):
    """Run `VelocityBlend.update_rows` in one compiled call.

    Copy ``rows`` to ``out``, run `_blend_kernel` on its position and velocity columns, put
    the blended velocity in (one call instead of five numpy slice operations a tick).
    """
    for i in range(rows.shape[0]):
        t_now[i] = t_s
        for k in range(rows.shape[1]):
            out[i, k] = rows[i, k]
    _blend_kernel(t_now, out[:, 0:3], out[:, 3:6], p, b, blended, t_last, gain_e, omega2)
    for i in range(rows.shape[0]):
        for k in range(3):
            out[i, 3 + k] = blended[i, k]


class VelocityBlend:
    """Per-row complementary filter for ``n`` vehicles (rows of ``(n, 3)`` arrays, any frame).

    ``update(t_s, pos, vel)`` returns the blended velocity (a new array); rows whose time did
    not advance return their previous output.  Pure: no clock, no I/O.
    """

    def __init__(self, n: int, omega_rad_s: float, damping: float = DAMPING) -> None:
        if not omega_rad_s >= 0.0:
            raise ValueError(f"velocity blend omega must be >= 0 rad/s, got {omega_rad_s!r}")
        self.omega = float(omega_rad_s)
        self.damping = float(damping)
        self._p = np.zeros((n, 3))
        self._b = np.zeros((n, 3))
        self._out = np.zeros((n, 3))
        self._t = np.full(n, np.nan)
        self._t_now = np.empty(n)

    @property
    def bias(self) -> np.ndarray:
        """The current correction ``b`` per row [m/s] (a copy)."""
        return self._b.copy()

    def kernel_state(self) -> tuple:
        """Return what `_blend_rows_kernel` reads and updates, for a compiled caller.

        (omega, t scratch, p, b, output, last times, 2 damping omega, omega^2); the arrays
        are the filter's own, changed in place.
        """
        return (self.omega, self._t_now, self._p, self._b, self._out, self._t,
                2.0 * self.damping * self.omega, self.omega * self.omega)

    def update(self, t_s, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Feed the position and velocity measured at ``t_s`` (scalar or one time per row)."""
        # one array layout for every caller: the kernel compiles once (before arming)
        pos = np.ascontiguousarray(np.asarray(pos, dtype=float).reshape(self._p.shape))
        vel = np.ascontiguousarray(np.asarray(vel, dtype=float).reshape(self._p.shape))
        if self.omega == 0.0:
            return vel.copy()
        t = np.empty(self._t.shape)
        t[:] = t_s
        _blend_kernel(t, pos, vel, self._p, self._b, self._out, self._t,
                      2.0 * self.damping * self.omega, self.omega * self.omega)
        return self._out.copy()

    def update_rows(self, t_s: float, rows: np.ndarray, out: np.ndarray) -> None:
        """Blend state rows: ``out[:] = rows`` with the blended velocity in ``out[:, 3:6]``.

        ``rows``: (n, >= 6) pos in 0:3, vel in 3:6; ``out`` the same shape.  The same kernel
        and floats as `update`, without its copies (`companion sim` calls it every tick).
        """
        if self.omega == 0.0:
            out[:] = rows
            return
        _blend_rows_kernel(float(t_s), rows, out, self._t_now, self._p, self._b, self._out,
                           self._t, 2.0 * self.damping * self.omega, self.omega * self.omega)
