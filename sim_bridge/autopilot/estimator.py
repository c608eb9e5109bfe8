"""PX4 EKF2-on-SIH estimate errors for the simulated autopilot (issue 8).

Real PX4 SIH adds large IMU noise and its EKF2 estimate is off the SIH truth; the companion
(and PX4's own attitude controller) only ever see the estimate.  `EstimateErrors` adds to
the true plant state, per vehicle, a seeded error that reproduces the figures measured from
the px4-sih-responses recordings by ``tools/measure_ekf_errors.py`` (output in
docs/px4-inner-loop.md, "Estimator realism"):

* a slow part: the measured drift (>90 % of the error power) with the measured standard
  deviation and correlation time.  It is a first-order Gauss-Markov (Ornstein-Uhlenbeck)
  process ``tau_s`` passed through a first-order lag ``smooth_tau_s`` (1.5 s): EKF2's drift is
  smooth.  A bare OU process is rough at short time scales: its 0.2 s moving-average residual
  was 6-25x the recording's (position 0.017-0.026 m against 0.001-0.003 m), which put 1.5 m/s^2
  of jitter into the companion's acceleration commands that real PX4 does not produce;
* a fast part, Gauss-Markov with ``fast_tau_s`` = 0.3 s, with the standard deviation that
  makes the model's 1 s and 0.2 s moving-average residuals those of the recording (fitted,
  within 20 %; EKF2 outputs are filtered, not white: white noise at every 10 ms tick gave 5x
  the tick-to-tick velocity jitter of the real LOCAL_POSITION_NED in the field160 flights).
  Both are started from their stationary distribution.

The estimate's delay against truth measured 0-30 ms (one 100 Hz sample or less); it is not
emulated separately (the telemetry rate and the companion's tick already hold it that long).

Deterministic: one `numpy.random.Generator` per fleet from ``seed``; the errors advance only
with `advance(dt)` (one call per fleet step), so a lockstep run is bit-identical for a seed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightcore.jit import kernel

_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Error statistics of the estimate (f450 recording, PX4 main 02e73e3b, SIH).

    ``kind``: "ekf" adds the errors, "ideal" reports the truth.
    """

    kind: str = "ekf"
    seed: int = 0
    # attitude [rad] roll, pitch, yaw: slow std (incl. the per-vehicle mean), tau, fast std
    att_slow_std: tuple[float, float, float] = (1.1 * _DEG, 0.8 * _DEG, 4.0 * _DEG)
    att_tau_s: tuple[float, float, float] = (3.0, 6.4, 15.5)
    att_fast_std: tuple[float, float, float] = (0.215 * _DEG, 0.115 * _DEG, 0.079 * _DEG)
    # velocity [m/s] ENU (E, N, U)
    vel_slow_std: tuple[float, float, float] = (0.23, 0.20, 0.18)
    vel_tau_s: tuple[float, float, float] = (2.5, 3.4, 4.6)
    vel_fast_std: tuple[float, float, float] = (0.042, 0.023, 0.038)
    # position [m] ENU (offset removed: the EKF origin is arbitrary)
    pos_slow_std: tuple[float, float, float] = (0.155, 0.152, 0.365)
    pos_tau_s: tuple[float, float, float] = (3.1, 4.2, 6.8)
    pos_fast_std: tuple[float, float, float] = (0.0089, 0.0082, 0.0037)
    fast_tau_s: float = 0.3
    smooth_tau_s: float = 1.5

    def __post_init__(self) -> None:
        if self.kind not in ("ekf", "ideal"):
            raise ValueError(f"estimator kind: must be 'ekf' or 'ideal' (got {self.kind!r})")

    @property
    def enabled(self) -> bool:
        """Whether errors are added (kind "ekf")."""
        return self.kind == "ekf"

    def scaled(self, scale: float) -> EstimatorConfig:
        """Return this estimator with every error std (``*_std``) times ``scale`` (taus kept)."""
        kw: dict[str, Any] = {f.name: tuple(scale * v for v in getattr(self, f.name))
              for f in dataclasses.fields(self) if f.name.endswith("_std")}
        return dataclasses.replace(self, **kw)


@kernel
def advance_errors(z, x1, slow, fast_x, phi, q, q_f, phi_sf, rows):
    """One step of every process from the deviates ``z`` (N, 18); ``rows[:, 0:9]`` the errors.

    The operations and their order are those of the numpy expressions it replaced.
    """
    phi_s = phi_sf[0]
    phi_f = phi_sf[1]
    for i in range(x1.shape[0]):
        for k in range(9):
            x1[i, k] = x1[i, k] * phi[k] + z[i, k] * q[k]
            slow[i, k] = slow[i, k] * phi_s + x1[i, k] * (1.0 - phi_s)
            fast_x[i, k] = fast_x[i, k] * phi_f + z[i, 9 + k] * q_f[k]
            rows[i, k] = slow[i, k] + fast_x[i, k]


class EstimateErrors:
    """Per-vehicle estimate errors: ``rows`` (N, 16) offsets to add to the plant rows.

    The offsets are pos 0:3, vel 3:6, Euler angles 6:9; the rest stays 0.
    """

    def __init__(self, n_vehicles: int, config: EstimatorConfig) -> None:
        self.config = c = config
        self.n = int(n_vehicles)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(c.seed), 0x45_4B_46]))
        self._std = np.array(c.pos_slow_std + c.vel_slow_std + c.att_slow_std, dtype=float)
        self._tau = np.array(c.pos_tau_s + c.vel_tau_s + c.att_tau_s, dtype=float)
        self._fast = np.array(c.pos_fast_std + c.vel_fast_std + c.att_fast_std, dtype=float)
        # slow: OU x1 (tau) -> lag x2 (smooth_tau); x1's std is set so that x2 has ``_std``
        ts = float(c.smooth_tau_s)
        self._ratio = self._tau / (self._tau + ts)          # Var(x2) = Var(x1) * ratio
        self._std1 = self._std / np.sqrt(self._ratio)
        z = self._rng.standard_normal((3, self.n, 9))
        self._x1 = z[0] * self._std1
        # stationary: Cov(x1, x2) = Var(x2), so x2 = ratio * x1 + independent part
        self._slow = (self._ratio * self._x1
                      + z[1] * self._std1 * np.sqrt(self._ratio - self._ratio ** 2))
        self._fast_x = z[2] * self._fast
        self.rows = np.zeros((self.n, 16))
        self._dt = -1.0
        # per-step factors of the last dt (arrays, changed in place: compiled callers bind them)
        self._phi = np.ones(9)
        self._q = np.zeros(9)
        self._q_f = np.zeros(9)
        self._phi_sf = np.ones(2)      # smooth lag, fast process
        self._compose()

    def _compose(self) -> None:
        self.rows[:, 0:9] = self._slow + self._fast_x

    def prepare(self, dt_s: float) -> None:
        """Set the per-step factors for steps of ``dt_s`` (> 0; a no-op when unchanged)."""
        if dt_s != self._dt:
            self._dt = dt_s
            self._phi[:] = np.exp(-dt_s / self._tau)
            self._q[:] = self._std1 * np.sqrt(1.0 - self._phi ** 2)
            phi_f = math.exp(-dt_s / self.config.fast_tau_s)
            self._phi_sf[:] = (math.exp(-dt_s / self.config.smooth_tau_s), phi_f)
            self._q_f[:] = self._fast * math.sqrt(1.0 - phi_f ** 2)

    def draw(self, n_steps: int) -> np.ndarray:
        """Draw the normal deviates of the next ``n_steps`` steps: (n_steps, N, 18).

        One draw of K steps is the stream K single draws would take, so a caller that steps in
        batches gets the same errors.
        """
        return self._rng.standard_normal((int(n_steps), self.n, 18))

    def kernel_arrays(self) -> tuple:
        """Return the arrays `advance_errors` works on in place (bound once by compiled callers)."""
        return (self._x1, self._slow, self._fast_x, self._phi, self._q, self._q_f,
                self._phi_sf, self.rows)

    def advance(self, dt_s: float) -> None:
        """Advance every process by ``dt_s`` (exact OU discretisation)."""
        if dt_s <= 0.0:
            return
        self.prepare(dt_s)
        advance_errors(self.draw(1)[0], *self.kernel_arrays())
