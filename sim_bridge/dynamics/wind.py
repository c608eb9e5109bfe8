"""External disturbance models d_ext(t) of eq. (1): a world-frame force and a body torque.

Every model is spatially uniform (all vehicles feel the same d_ext(t), as in the paper) and
exposes the same three things to the numba kernel: ``kind_code``, a float64 ``params``
vector and a ``table`` (K, 6) (empty for analytic models).  ``force_torque`` (python) calls
the very same compiled evaluator as the kernel, so logs and physics cannot disagree.

Models
------
``none``          zero.
``paper``         section V, exactly: F = [0.5cos(0.5t)+0.5sin(0.5t), 0.6sin(0.2t)+0.4cos(0.4t),
                  0.5cos(0.5t)] N (ENU), tau = [0.1cos t, 0.1sin t, 0.5cos(0.5t)] N m (body
                  roll/pitch/yaw rows of eq. (1)), each axis multiplied by a scale factor.
``constant``      constant force and torque.
``gusts``         a seeded sequence of (1 - cos) gusts on top of a mean force, tabulated.
``dryden_like``   seeded first-order Gauss-Markov (exponentially correlated) noise per axis on
                  top of a mean, tabulated.  *Not* the Dryden spectra (those are shaped by
                  airspeed and scale lengths); hence the name.

Tabulated models are linearly interpolated; beyond ``horizon_s`` the table repeats.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from flightcore.errors import ConfigError
from flightcore.jit import kernel

WIND_NONE = 0
WIND_PAPER = 1
WIND_CONSTANT = 2
WIND_TABLE = 3          # gusts and dryden_like both evaluate a table
KIND_CODES = {"none": WIND_NONE, "paper": WIND_PAPER, "constant": WIND_CONSTANT,
              "gusts": WIND_TABLE, "dryden_like": WIND_TABLE}

_EMPTY_TABLE = np.zeros((0, 6))


@kernel
def wind_eval(kind: int, params: np.ndarray, table: np.ndarray, t_s: float,
              out: np.ndarray) -> None:
    """Write [F_x, F_y, F_z (N, ENU), tau_phi, tau_theta, tau_psi (N m, body)] into ``out``.

    ``params``: paper -> 6 scale factors; constant -> the 6 values; table -> [dt_s].
    """
    if kind == WIND_PAPER:
        out[0] = params[0] * (0.5 * math.cos(0.5 * t_s) + 0.5 * math.sin(0.5 * t_s))
        out[1] = params[1] * (0.6 * math.sin(0.2 * t_s) + 0.4 * math.cos(0.4 * t_s))
        out[2] = params[2] * (0.5 * math.cos(0.5 * t_s))
        out[3] = params[3] * (0.1 * math.cos(t_s))
        out[4] = params[4] * (0.1 * math.sin(t_s))
        out[5] = params[5] * (0.5 * math.cos(0.5 * t_s))
    elif kind == WIND_CONSTANT:
        for k in range(6):
            out[k] = params[k]
    elif kind == WIND_TABLE:
        n = table.shape[0]
        u = t_s / params[0]
        if u < 0.0:
            u = 0.0
        j = int(u)
        a = u - j
        j0 = j % n
        j1 = (j + 1) % n
        for k in range(6):
            out[k] = (1.0 - a) * table[j0, k] + a * table[j1, k]
    else:
        for k in range(6):
            out[k] = 0.0


@kernel
def wind_samples(kind: int, params: np.ndarray, table: np.ndarray, t0_s: float, h_s: float,
                 out: np.ndarray) -> None:
    """Write d_ext at t0 + j h into ``out[j]`` for every row j of ``out`` (as `wind_eval`).

    The plant's RK4 needs three samples a step; for the paper's sinusoids they are rotated
    from the first (angle addition) instead of evaluated, so a step costs 6 multiply-adds in
    place of 24 sines and cosines.  Re-anchored every ``_ANCHOR`` samples: the rotated values
    are within a few ulp of `wind_eval` (tested).
    """
    n = out.shape[0]
    if kind != WIND_PAPER:
        for j in range(n):
            wind_eval(kind, params, table, t0_s + j * h_s, out[j])
        return
    # (cos, sin) of the four angular rates 0.5, 0.2, 0.4, 1 rad/s, and their per-sample turns
    r0c, r0s = math.cos(0.5 * h_s), math.sin(0.5 * h_s)
    r1c, r1s = math.cos(0.2 * h_s), math.sin(0.2 * h_s)
    r2c, r2s = math.cos(0.4 * h_s), math.sin(0.4 * h_s)
    r3c, r3s = math.cos(h_s), math.sin(h_s)
    c0 = s0 = c1 = s1 = c2 = s2 = c3 = s3 = 0.0
    for j in range(n):
        if j % _ANCHOR == 0:
            t = t0_s + j * h_s
            c0, s0 = math.cos(0.5 * t), math.sin(0.5 * t)
            c1, s1 = math.cos(0.2 * t), math.sin(0.2 * t)
            c2, s2 = math.cos(0.4 * t), math.sin(0.4 * t)
            c3, s3 = math.cos(t), math.sin(t)
        else:
            c0, s0 = c0 * r0c - s0 * r0s, s0 * r0c + c0 * r0s
            c1, s1 = c1 * r1c - s1 * r1s, s1 * r1c + c1 * r1s
            c2, s2 = c2 * r2c - s2 * r2s, s2 * r2c + c2 * r2s
            c3, s3 = c3 * r3c - s3 * r3s, s3 * r3c + c3 * r3s
        out[j, 0] = params[0] * (0.5 * c0 + 0.5 * s0)
        out[j, 1] = params[1] * (0.6 * s1 + 0.4 * c2)
        out[j, 2] = params[2] * (0.5 * c0)
        out[j, 3] = params[3] * (0.1 * c3)
        out[j, 4] = params[4] * (0.1 * s3)
        out[j, 5] = params[5] * (0.5 * c0)


_ANCHOR = 64


class WindModel(Protocol):
    """What the Fleet needs from a disturbance model."""

    kind_code: int
    params: np.ndarray
    table: np.ndarray

    def force_torque(self, t_s: float, pos_enu_m: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """(force_enu_n (3,), torque_body_n_m (3,)) at time ``t_s`` (position is ignored)."""
        ...


class KernelWind:
    """A disturbance model defined by (kind_code, params, table); see the module docstring."""

    def __init__(self, name: str, kind_code: int, params: np.ndarray,
                 table: np.ndarray | None = None) -> None:
        self.name = name
        self.kind_code = int(kind_code)
        self.params = np.ascontiguousarray(params, dtype=np.float64)
        self.table = np.ascontiguousarray(_EMPTY_TABLE if table is None else table,
                                          dtype=np.float64)
        if self.kind_code == WIND_TABLE and (self.table.shape[0] < 2 or self.params[0] <= 0):
            raise ValueError("tabulated wind needs >= 2 rows and a positive dt")

    def force_torque(self, t_s: float, pos_enu_m: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """(force_enu_n (3,), torque_body_n_m (3,)) at ``t_s``; spatially uniform."""
        out = np.zeros(6)
        wind_eval(self.kind_code, self.params, self.table, float(t_s), out)
        return out[:3], out[3:]

    def __repr__(self) -> str:
        return f"KernelWind({self.name!r})"


# --- constructors -----------------------------------------------------------------------------

def no_wind() -> KernelWind:
    """d_ext = 0."""
    return KernelWind("none", WIND_NONE, np.zeros(6))


def paper_wind(force_scale: Any = (1.0, 1.0, 1.0),
               torque_scale: Any = (1.0, 1.0, 1.0)) -> KernelWind:
    """Build the paper's section-V d_ext(t), each axis multiplied by its scale factor."""
    p = np.concatenate([np.asarray(force_scale, float), np.asarray(torque_scale, float)])
    if p.shape != (6,):
        raise ValueError("force_scale and torque_scale need 3 elements each")
    return KernelWind("paper", WIND_PAPER, p)


def constant_wind(force_enu_n: Any = (0.0, 0.0, 0.0),
                  torque_body_n_m: Any = (0.0, 0.0, 0.0)) -> KernelWind:
    """Constant force (ENU) and torque (body)."""
    p = np.concatenate([np.asarray(force_enu_n, float), np.asarray(torque_body_n_m, float)])
    if p.shape != (6,):
        raise ValueError("force_enu_n and torque_body_n_m need 3 elements each")
    return KernelWind("constant", WIND_CONSTANT, p)


def gust_wind(seed: int = 0, mean_force_enu_n: Any = (0.0, 0.0, 0.0),
              force_amplitude_n: Any = (1.0, 1.0, 0.3),
              torque_amplitude_n_m: Any = (0.02, 0.02, 0.02),
              mean_interval_s: float = 8.0, duration_s: Any = (1.0, 4.0),
              horizon_s: float = 1200.0, table_dt_s: float = 0.01) -> KernelWind:
    """Build seeded (1 - cos) gusts; they may overlap.

    Start times are Poisson(mean_interval_s), durations uniform in ``duration_s``, signed
    amplitudes uniform in [-A, A] per axis.
    """
    rng = np.random.default_rng(seed)
    n = int(math.ceil(horizon_s / table_dt_s)) + 1
    t = np.arange(n) * table_dt_s
    table = np.zeros((n, 6))
    table[:, :3] = np.asarray(mean_force_enu_n, float)
    amp = np.concatenate([np.asarray(force_amplitude_n, float),
                          np.asarray(torque_amplitude_n_m, float)])
    d_min, d_max = float(duration_s[0]), float(duration_s[1])
    if not (0.0 < d_min <= d_max) or mean_interval_s <= 0.0:
        raise ValueError("gusts need 0 < duration_s[0] <= duration_s[1] and mean_interval_s > 0")
    t0 = rng.exponential(mean_interval_s)
    while t0 < horizon_s:
        dur = rng.uniform(d_min, d_max)
        a = rng.uniform(-1.0, 1.0, 6) * amp
        m = (t >= t0) & (t <= t0 + dur)
        shape = 0.5 * (1.0 - np.cos(2.0 * math.pi * (t[m] - t0) / dur))
        table[m] += shape[:, None] * a[None, :]
        t0 += dur + rng.exponential(mean_interval_s)
    return KernelWind("gusts", WIND_TABLE, np.array([table_dt_s]), table)


def dryden_like_wind(seed: int = 0, mean_force_enu_n: Any = (0.0, 0.0, 0.0),
                     sigma_force_n: Any = (0.5, 0.5, 0.2),
                     sigma_torque_n_m: Any = (0.02, 0.02, 0.02),
                     correlation_time_s: float = 2.0, horizon_s: float = 1200.0,
                     table_dt_s: float = 0.01) -> KernelWind:
    """Build seeded exponentially-correlated noise (first-order filtered white) plus a mean force.

    The noise has standard deviations ``sigma_*`` and correlation time ``correlation_time_s``.
    """
    if correlation_time_s <= 0.0:
        raise ValueError("correlation_time_s must be > 0")
    rng = np.random.default_rng(seed)
    n = int(math.ceil(horizon_s / table_dt_s)) + 1
    sigma = np.concatenate([np.asarray(sigma_force_n, float), np.asarray(sigma_torque_n_m, float)])
    a = math.exp(-table_dt_s / correlation_time_s)
    b = math.sqrt(1.0 - a * a)
    w = rng.standard_normal((n, 6))
    x = np.zeros((n, 6))
    x[0] = sigma * w[0]
    for k in range(1, n):
        x[k] = a * x[k - 1] + b * sigma * w[k]
    x[:, :3] += np.asarray(mean_force_enu_n, float)
    return KernelWind("dryden_like", WIND_TABLE, np.array([table_dt_s]), x)


_BUILDERS = {"none": no_wind, "paper": paper_wind, "constant": constant_wind,
             "gusts": gust_wind, "dryden_like": dryden_like_wind}
_VECTOR_KEYS = {"force_scale", "torque_scale", "force_enu_n", "torque_body_n_m",
                "mean_force_enu_n", "force_amplitude_n", "torque_amplitude_n_m",
                "sigma_force_n", "sigma_torque_n_m"}


def wind_from_config(cfg: dict | None, path: str = "wind") -> KernelWind:
    """Build a disturbance model from a mission ``wind`` mapping.

    E.g. ``{"model": "paper", "torque_scale": [1, 1, 0.3]}``.  The other keys are the keyword
    arguments of the matching constructor (``paper_wind``, ``constant_wind``, ``gust_wind``,
    ``dryden_like_wind``).  Errors are :class:`flightcore.errors.ConfigError` naming the key path.
    """
    if cfg is None:
        return no_wind()
    if not isinstance(cfg, dict):
        raise ConfigError(path, f"must be a mapping (got {type(cfg).__name__})")
    model = cfg.get("model", "none")
    if model not in _BUILDERS:
        raise ConfigError(f"{path}.model", f"must be one of {sorted(_BUILDERS)} (got {model!r})")
    builder = _BUILDERS[model]
    allowed = set(builder.__code__.co_varnames[:builder.__code__.co_argcount])
    kwargs = {}
    for key, value in cfg.items():
        if key == "model":
            continue
        if key not in allowed:
            raise ConfigError(f"{path}.{key}",
                               f"unknown key for model {model!r} (allowed: {sorted(allowed)})")
        if key in _VECTOR_KEYS:
            arr = np.asarray(value, dtype=float) if isinstance(value, (list, tuple)) else None
            if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise ConfigError(f"{path}.{key}",
                                  f"must be a list of 3 finite numbers (got {value!r})")
            value = arr
        elif key == "duration_s":
            if not (isinstance(value, (list, tuple)) and len(value) == 2):
                raise ConfigError(f"{path}.{key}", f"must be [min_s, max_s] (got {value!r})")
        elif key == "seed":
            if not isinstance(value, int) or isinstance(value, bool):
                raise ConfigError(f"{path}.{key}", f"must be an integer (got {value!r})")
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise ConfigError(f"{path}.{key}", f"must be a number > 0 (got {value!r})")
        kwargs[key] = value
    try:
        return builder(**kwargs)
    except ValueError as exc:
        raise ConfigError(path, str(exc)) from exc
