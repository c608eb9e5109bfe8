"""Estimate errors (sim_bridge.autopilot.estimator): seeded, deterministic, measured statistics."""
import numpy as np
import pytest

from sim_bridge.autopilot.estimator import EstimateErrors, EstimatorConfig


def _series(seed, n_steps=60000, dt=0.01):
    e = EstimateErrors(3, EstimatorConfig(seed=seed))
    out = np.empty((n_steps, 3, 9))
    for k in range(n_steps):
        e.advance(dt)
        out[k] = e.rows[:, 0:9]
    return out


def test_same_seed_gives_bit_identical_errors_and_another_seed_does_not():
    a, b, c = _series(7, 500), _series(7, 500), _series(8, 500)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_long_run_std_matches_the_configured_slow_plus_fast_std():
    cfg = EstimatorConfig()
    x = _series(1)                                   # 600 s, 3 vehicles
    want = np.sqrt(np.array(cfg.pos_slow_std + cfg.vel_slow_std + cfg.att_slow_std) ** 2
                   + np.array(cfg.pos_fast_std + cfg.vel_fast_std + cfg.att_fast_std) ** 2)
    got = x.reshape(-1, 9).std(axis=0)
    # 600 s / tau (3-15 s) = 40-200 correlation times per vehicle: ~10-25 % sampling error
    assert np.all(np.abs(got / want - 1.0) < 0.35), got / want


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError):
        EstimatorConfig(kind="kalman")


# The recording's moving-average residuals of (estimate - truth), f450, from
# `python tools/measure_ekf_errors.py` (docs/px4-inner-loop.md): 1 s ("fast std") and 0.2 s.
# pe pn pu ve vn vu r p y
_REC_RES_1S = (0.008, 0.007, 0.008, 0.030, 0.017, 0.026, 0.15, 0.08, 0.06)
_REC_RES_02S = (0.0023, 0.0030, 0.0011, 0.0118, 0.0064, 0.0105, 0.067, 0.033, 0.028)


def _residual_std(x, k):
    ma = np.apply_along_axis(lambda c: np.convolve(c, np.ones(k) / k, mode="same"), 0, x)
    return (x - ma)[k:-k].std(axis=0)


def test_short_time_roughness_matches_the_px4_recording():
    """A bare OU drift is rough at short time scales (0.2 s residual 6-25x the recording's)."""
    x = _series(3, n_steps=30000)[:, 0, :].copy()          # 300 s of one vehicle
    x[:, 6:9] = np.degrees(x[:, 6:9])
    for k, want in ((100, _REC_RES_1S), (20, _REC_RES_02S)):
        ratio = _residual_std(x, k) / np.array(want)
        assert np.all((ratio > 0.6) & (ratio < 1.6)), (k, ratio.round(2))
