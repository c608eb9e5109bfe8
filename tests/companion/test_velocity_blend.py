"""VelocityBlend: a velocity that agrees with the position, without lag on fast changes."""
import numpy as np
import pytest

from companion.velocity_blend import VelocityBlend


def _run(blend, t, p, v):
    return np.array([blend.update(tk, pk, vk) for tk, pk, vk in zip(t, p, v)])


def test_a_constant_velocity_bias_is_removed_and_the_derivative_of_position_is_kept():
    t = np.arange(0.0, 20.0, 0.02)                      # 50 Hz, like LOCAL_POSITION_NED
    true_v = np.stack([0.5 * np.cos(0.3 * t), 0.2 * np.ones_like(t), 0 * t], axis=1)
    p = np.cumsum(true_v, axis=0) * 0.02
    bias = np.array([0.2, -0.15, 0.1])
    out = _run(VelocityBlend(1, 3.0), t, p[:, None, :], (true_v + bias)[:, None, :])[:, 0]
    late = t > 5.0
    assert np.abs(out[late] - true_v[late]).max() < 0.01
    assert np.abs((true_v + bias)[late] - true_v[late]).max() > 0.1   # the input had it


def test_a_velocity_step_passes_without_lag_and_position_noise_stays_small():
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 10.0, 0.02)
    v = np.where(t >= 5.0, 1.0, 0.0)
    p = np.cumsum(v) * 0.02 + rng.normal(0.0, 0.003, t.size)          # 3 mm position noise
    vv = np.stack([v, 0 * v, 0 * v], 1)[:, None, :]
    pp = np.stack([p, 0 * p, 0 * p], 1)[:, None, :]
    out = _run(VelocityBlend(1, 3.0), t, pp, vv)[:, 0, 0]
    k = np.searchsorted(t, 5.0)
    assert out[k] == pytest.approx(1.0, abs=0.05)      # the step is there at once
    assert np.std(out[100:k]) < 0.03                    # 3 mm noise -> < 3 cm/s


def test_omega_zero_returns_the_reported_velocity():
    b = VelocityBlend(2, 0.0)
    v = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert np.array_equal(b.update(0.1, np.zeros((2, 3)), v), v)


def test_repeated_time_holds_the_output_and_a_long_gap_restarts():
    b = VelocityBlend(1, 3.0)
    b.update(0.0, [[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    b.update(0.02, [[0.01, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    first = b.update(0.04, [[0.02, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    again = b.update(0.04, [[5.0, 5.0, 5.0]], [[9.0, 9.0, 9.0]])
    assert np.array_equal(first, again)
    assert np.any(b.bias != 0.0)
    after_gap = b.update(10.0, [[3.0, 0.0, 0.0]], [[0.7, 0.0, 0.0]])
    assert np.array_equal(after_gap, [[0.7, 0.0, 0.0]]) and not np.any(b.bias)


def test_a_reboot_restarts_and_a_reordered_old_sample_is_ignored():
    # found by the fault table (docs/reliability.md): after a vehicle's time_boot_ms restarted,
    # every later sample had dt < 0 and the output stayed frozen at the pre-reboot velocity
    # until the new boot time passed the old one (40 s): the formation flew on it
    b = VelocityBlend(1, 3.0)
    for k in range(25):                                            # 40.00 .. 40.48 s
        b.update(40.0 + 0.02 * k, [[0.02 * k, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    late = b.update(40.5, [[0.5, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    stale = b.update(40.3, [[9.0, 9.0, 9.0]], [[-5.0, 0.0, 0.0]])   # reordered: 0.2 s old
    assert np.array_equal(stale, late)
    after_reboot = b.update(0.0, [[0.6, 0.0, 0.0]], [[-0.4, 0.2, 0.0]])
    assert np.array_equal(after_reboot, [[-0.4, 0.2, 0.0]]) and not np.any(b.bias)
    nxt = b.update(0.02, [[0.592, 0.004, 0.0]], [[-0.4, 0.2, 0.0]])
    assert np.allclose(nxt, [[-0.4, 0.2, 0.0]], atol=0.01)           # and follows from there


def test_negative_omega_is_refused():
    with pytest.raises(ValueError, match="omega"):
        VelocityBlend(1, -1.0)


def test_that_the_compiled_blend_reproduces_the_numpy_version_bit_for_bit():
    """3000 updates of 3 rows with steps, repeats, reordered samples, gaps and reboots (scalar
    and per-row times): the digest of every output was recorded from the numpy version of
    `VelocityBlend.update` (main ee12444) that the numba kernel replaced."""
    import hashlib

    rng = np.random.default_rng(5)
    b = VelocityBlend(3, 2.0)
    t = np.zeros(3)
    h = hashlib.sha256()
    for k in range(3000):
        t = t + rng.choice([0.004, 0.01, 0.02, 0.0, -0.003, 0.7, -0.9], size=3,
                           p=[0.3, 0.3, 0.3, 0.04, 0.03, 0.015, 0.015])
        pos = rng.normal(0, 5, (3, 3))
        vel = rng.normal(0, 2, (3, 3))
        out = b.update(t if k % 2 else float(t[0]), pos, vel)
        h.update(",".join(float(x).hex() for x in out.ravel()).encode())
    assert h.hexdigest() == "0d6f2095c9774175979775f275b174c64fd858bf8e204bfad6041eab53ca35a2"
