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
