"""PX4 EKF2-on-SIH estimate errors for the simulated autopilot (issue 8).

Real PX4 SIH adds large IMU noise and its EKF2 estimate is off the SIH truth; the companion
(and PX4's own attitude controller) only ever see the estimate.  `EstimateErrors` adds to
the true plant state, per vehicle, a seeded error that reproduces the figures measured from
the px4-sih-responses recordings by ``tools/measure_ekf_errors.py`` (output in
docs/px4-inner-loop.md, "Estimator realism"):

* a slow part: a first-order Gauss-Markov (Ornstein-Uhlenbeck) process per signal with the
  measured standard deviation and correlation time (the EKF's attitude/velocity/position
  drift, >90 % of the error power), started from its stationary distribution;
* a fast part with the measured residual standard deviation (what a 1 s moving average
  leaves), also Gauss-Markov with ``fast_tau_s`` = 0.3 s: EKF2 outputs are filtered, not
  white (white noise at every 10 ms tick gave 5x the tick-to-tick velocity jitter of the real
  LOCAL_POSITION_NED in the field160 flights).

The estimate's delay against truth measured 0-30 ms (one 100 Hz sample or less); it is not
emulated separately (the telemetry rate and the companion's tick already hold it that long).

Deterministic: one `numpy.random.Generator` per fleet from ``seed``; the errors advance only
with `advance(dt)` (one call per fleet step), so a lockstep run is bit-identical for a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Error statistics (f450 recording, PX4 main 02e73e3b, SIH).  ``kind``: "ekf" adds the
    errors, "ideal" reports the truth."""

    kind: str = "ekf"
    seed: int = 0
    # attitude [rad] roll, pitch, yaw: slow std (incl. the per-vehicle mean), tau, fast std
    att_slow_std: tuple[float, float, float] = (1.1 * _DEG, 0.8 * _DEG, 4.0 * _DEG)
    att_tau_s: tuple[float, float, float] = (3.0, 6.4, 15.5)
    att_fast_std: tuple[float, float, float] = (0.15 * _DEG, 0.08 * _DEG, 0.06 * _DEG)
    # velocity [m/s] ENU (E, N, U)
    vel_slow_std: tuple[float, float, float] = (0.23, 0.20, 0.18)
    vel_tau_s: tuple[float, float, float] = (2.5, 3.4, 4.6)
    vel_fast_std: tuple[float, float, float] = (0.03, 0.017, 0.026)
    # position [m] ENU (offset removed: the EKF origin is arbitrary)
    pos_slow_std: tuple[float, float, float] = (0.155, 0.152, 0.365)
    pos_tau_s: tuple[float, float, float] = (3.1, 4.2, 6.8)
    pos_fast_std: tuple[float, float, float] = (0.008, 0.007, 0.008)
    fast_tau_s: float = 0.3

    def __post_init__(self) -> None:
        if self.kind not in ("ekf", "ideal"):
            raise ValueError(f"estimator kind: must be 'ekf' or 'ideal' (got {self.kind!r})")

    @property
    def enabled(self) -> bool:
        return self.kind == "ekf"


class EstimateErrors:
    """Per-vehicle estimate errors: ``rows`` (N, 16) offsets to add to the plant rows
    (pos 0:3, vel 3:6, Euler angles 6:9; the rest stays 0)."""

    def __init__(self, n_vehicles: int, config: EstimatorConfig) -> None:
        self.config = c = config
        self.n = int(n_vehicles)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(c.seed), 0x45_4B_46]))
        self._std = np.array(c.pos_slow_std + c.vel_slow_std + c.att_slow_std, dtype=float)
        self._tau = np.array(c.pos_tau_s + c.vel_tau_s + c.att_tau_s, dtype=float)
        self._fast = np.array(c.pos_fast_std + c.vel_fast_std + c.att_fast_std, dtype=float)
        self._slow = self._rng.standard_normal((self.n, 9)) * self._std
        self._fast_x = self._rng.standard_normal((self.n, 9)) * self._fast
        self.rows = np.zeros((self.n, 16))
        self._dt = -1.0
        self._phi = np.ones(9)
        self._q = np.zeros(9)
        self._phi_f = 1.0
        self._q_f = np.zeros(9)
        self._compose()

    def _compose(self) -> None:
        self.rows[:, 0:9] = self._slow + self._fast_x

    def advance(self, dt_s: float) -> None:
        """Advance every process by ``dt_s`` (exact OU discretisation)."""
        if dt_s <= 0.0:
            return
        if dt_s != self._dt:
            self._dt = dt_s
            self._phi = np.exp(-dt_s / self._tau)
            self._q = self._std * np.sqrt(1.0 - self._phi ** 2)
            self._phi_f = math.exp(-dt_s / self.config.fast_tau_s)
            self._q_f = self._fast * math.sqrt(1.0 - self._phi_f ** 2)
        z = self._rng.standard_normal((self.n, 18))
        self._slow = self._slow * self._phi + z[:, 0:9] * self._q
        self._fast_x = self._fast_x * self._phi_f + z[:, 9:18] * self._q_f
        self._compose()
