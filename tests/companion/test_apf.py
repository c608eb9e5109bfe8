"""Tier 1: APF field (eqs. 6-10, corrected gradients) and the ApfShaper reference generator."""

import math

import numpy as np
import pytest

from companion.guidance.apf import (
    ApfParams,
    ApfShaper,
    attractive_force,
    attractive_potential,
    pack_obstacles,
    repulsive_force,
    repulsive_potential,
    surface_clearance_m,
    vortex_force,
    vortex_sign,
)
from companion.obstacle import Obstacle, cylinder_distance

PARAMS = ApfParams()
TREES = [Obstacle((0.0, 0.0), 0.3, 2.5, 1.5), Obstacle((1.5, 1.0), 0.2, 4.0, 1.0)]


def _num_grad(f, p, h=1e-6):
    g = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[i] = (f(p + e) - f(p - e)) / (2 * h)
    return g


def test_that_attractive_force_is_the_negative_gradient_of_eq6():
    rng = np.random.default_rng(1)
    for _ in range(50):
        p, goal = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3)
        num = -_num_grad(lambda q, g=goal: attractive_potential(q, g, 3.0), p)
        np.testing.assert_allclose(attractive_force(p, goal, 3.0), num, rtol=1e-6, atol=1e-6)


def test_that_repulsive_force_is_the_negative_gradient_of_eq8_everywhere():
    obs = pack_obstacles(TREES, PARAMS)
    rng = np.random.default_rng(2)
    checked = 0
    while checked < 300:
        p = rng.uniform([-2.5, -2.5, 0.0], [3.5, 3.0, 4.5])
        d = surface_clearance_m(p, obs)
        if abs(d) < 1e-3:    # the kink of the distance function at the surface
            continue
        f = repulsive_force(p, obs, PARAMS.k_r)
        num = -_num_grad(lambda q: repulsive_potential(q, obs, PARAMS.k_r), p)
        np.testing.assert_allclose(f, num, rtol=1e-4, atol=1e-5 * max(1.0, np.abs(f).max()))
        checked += 1


def test_that_cylinder_distance_is_to_the_surface_below_the_top_and_to_the_rim_above():
    d, *g = cylinder_distance(2.0, 0.0, 1.0, 0.0, 0.0, 0.5, 3.0)
    assert d == pytest.approx(1.5) and g == pytest.approx([1.0, 0.0, 0.0])
    d, *g = cylinder_distance(0.1, 0.0, 4.0, 0.0, 0.0, 0.5, 3.0)
    assert d == pytest.approx(1.0) and g == pytest.approx([0.0, 0.0, 1.0])
    d, *g = cylinder_distance(3.5, 0.0, 7.0, 0.0, 0.0, 0.5, 3.0)
    assert d == pytest.approx(5.0) and g == pytest.approx([0.6, 0.0, 0.8])


def test_that_repulsion_is_capped_and_still_pushes_outwards_inside_the_obstacle():
    obs = pack_obstacles(TREES[:1], PARAMS)
    for x in (0.31, 0.305, 0.2, 0.05):   # near the surface and inside
        f = repulsive_force((x, 0.0, 1.0), obs, PARAMS.k_r)
        assert np.linalg.norm(f) <= PARAMS.max_repulsive_force * (1 + 1e-9)
        assert f[0] > 0.0
    assert np.allclose(repulsive_force((0.3 + 1.6, 0.0, 1.0), obs, PARAMS.k_r), 0.0)


def test_that_the_vortex_is_orthogonal_to_the_repulsive_gradient():
    obs = pack_obstacles(TREES, PARAMS)
    rng = np.random.default_rng(3)
    for _ in range(200):
        p = rng.uniform([-2, -2, 0], [3, 3, 4.5])
        signs = rng.choice([-1.0, 1.0], 2)
        fr = repulsive_force(p, obs, PARAMS.k_r)
        fv = vortex_force(p, obs, PARAMS.k_r, 1.0, signs)
        if len(obs) == 1 or surface_clearance_m(p, obs[:1]) > 1.5 or \
                surface_clearance_m(p, obs[1:]) > 1.0:
            assert abs(fv @ fr) <= 1e-9 * (1 + np.linalg.norm(fv) * np.linalg.norm(fr))


def test_that_vortex_sign_passes_on_the_requested_side():
    # travelling +x; passing on -y (right) means circulating counter-clockwise (+1)
    assert vortex_sign((1.0, 0.0), (0.0, -1.0)) == 1.0
    assert vortex_sign((1.0, 0.0), (0.0, 1.0)) == -1.0
    obs = pack_obstacles(TREES[:1], PARAMS)
    # vehicle approaching from -x: +1 pushes it towards -y
    assert vortex_force((-0.8, 0.0, 1.0), obs, PARAMS.k_r, 1.0, [1.0])[1] < 0.0


def _fly_lane(shaper, y_nom=0.0, speed=1.0, t_end=20.0, dt=0.01):
    st = shaper.initial_state(0.0)
    rows = []
    for k in range(1, int(t_end / dt)):
        t = k * dt
        st, r = shaper.step(st, t, (speed * t, y_nom, 2.0), (speed, 0.0, 0.0), (0.0, 0.0, 0.0))
        rows.append((t, *r.pos_enu_m, *r.delta_pos_enu_m, *r.delta_vel_enu_m_s,
                     *r.delta_acc_enu_m_s2, r.clearance_m))
    return np.array(rows)


def test_that_without_obstacles_the_reference_is_the_nominal():
    a = _fly_lane(ApfShaper([], PARAMS), t_end=3.0)
    assert np.all(a[:, 4:13] == 0.0) and np.all(np.isinf(a[:, 13]))


@pytest.mark.parametrize("y_obs", [0.0, 0.2, -0.4, 0.7])
def test_that_the_shaped_reference_clears_an_obstacle_on_the_path_and_returns(y_obs):
    tree = Obstacle((8.0, y_obs), 0.25, 4.0, 1.5)
    a = _fly_lane(ApfShaper([tree], PARAMS))
    assert a[:, 13].min() >= 0.5                       # design clearance of the reference
    dv = np.linalg.norm(np.diff(a[:, 7:10], axis=0), axis=1)
    assert dv.max() <= PARAMS.max_deflection_accel_m_s2 * 0.01 * (1 + 1e-9)  # continuous vel
    assert np.linalg.norm(a[:, 10:13], axis=1).max() <= PARAMS.max_deflection_accel_m_s2 + 1e-9
    after = a[a[:, 0] > 8.0 + 5.0]                     # 5 s after the nominal passed it
    assert np.linalg.norm(after[:, 4:7], axis=1).max() < 0.05


def test_that_a_follower_passes_on_the_side_of_its_hint():
    tree = Obstacle((8.0, 0.0), 0.25, 4.0, 1.5)
    for side in (-1.0, 1.0):
        a = _fly_lane(ApfShaper([tree], PARAMS, side_hint_xy=(0.0, side)))
        at = a[np.argmin(np.abs(a[:, 1] - 8.0))]
        assert np.sign(at[2]) == side


def test_that_step_is_pure_and_rejects_time_going_backwards():
    sh = ApfShaper(TREES, PARAMS)
    st0 = sh.initial_state(0.0)
    st1, _ = sh.step(st0, 0.01, (-0.8, 0.0, 2.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert np.all(st0.delta_vel_enu_m_s == 0.0) and np.all(st0.vortex_signs == 0.0)
    assert np.any(st1.delta_vel_enu_m_s != 0.0)
    with pytest.raises(ValueError, match="backwards"):
        sh.step(st1, 0.0, (0, 0, 2), (0, 0, 0), (0, 0, 0))


def test_that_bad_obstacles_and_params_are_rejected():
    with pytest.raises(ValueError, match="obstacle 0"):
        pack_obstacles([Obstacle((0, 0), -1.0, 2.0, 1.0)], PARAMS)
    with pytest.raises(ValueError, match="k_a"):
        ApfParams(k_a=0.0)
    assert math.isfinite(ApfShaper(TREES).initial_state().t_s)
