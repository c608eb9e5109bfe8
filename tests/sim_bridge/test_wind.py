"""Tier-1 tests of the disturbance models and of the paper's yaw-torque trap on an F450."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightcore.errors import ConfigError
from sim_bridge.dynamics import ATTITUDE, Fleet, QuadrotorParams, VehicleState, wind_from_config
from sim_bridge.dynamics.mixer import mixer_matrix
from sim_bridge.dynamics.wind import dryden_like_wind, gust_wind, paper_wind

PARAMS = QuadrotorParams()


@pytest.mark.parametrize("t", [0.0, 1.3, 7.0, 42.5])
def test_that_paper_wind_matches_section_v_at_given_times(t):
    force, torque = paper_wind().force_torque(t)
    expected_f = [0.5 * math.cos(0.5 * t) + 0.5 * math.sin(0.5 * t),
                  0.6 * math.sin(0.2 * t) + 0.4 * math.cos(0.4 * t),
                  0.5 * math.cos(0.5 * t)]
    expected_tau = [0.1 * math.cos(t), 0.1 * math.sin(t), 0.5 * math.cos(0.5 * t)]
    np.testing.assert_allclose(force, expected_f, rtol=0, atol=1e-15)
    np.testing.assert_allclose(torque, expected_tau, rtol=0, atol=1e-15)


def test_that_paper_values_at_t0_are_the_printed_amplitudes():
    force, torque = paper_wind().force_torque(0.0)
    np.testing.assert_allclose(force, [0.5, 0.4, 0.5])
    np.testing.assert_allclose(torque, [0.1, 0.0, 0.5])


def test_that_per_axis_scale_factors_scale_each_axis():
    t = 2.0
    f0, tau0 = paper_wind().force_torque(t)
    f1, tau1 = paper_wind([1.0, 0.5, 0.0], [1.0, 1.0, 0.2]).force_torque(t)
    np.testing.assert_allclose(f1, f0 * [1.0, 0.5, 0.0])
    np.testing.assert_allclose(tau1, tau0 * [1.0, 1.0, 0.2])


def test_that_wind_from_config_builds_every_model_and_the_fleet_reports_it():
    for cfg in ({"model": "none"}, {"model": "paper", "torque_scale": [1, 1, 0.3]},
                {"model": "constant", "force_enu_n": [1, 0, 0]},
                {"model": "gusts", "seed": 3, "horizon_s": 60.0},
                {"model": "dryden_like", "seed": 3, "horizon_s": 60.0}):
        wind = wind_from_config(cfg)
        fleet = Fleet(PARAMS, wind, [[0.0, 0.0, 1.0]], [0.0])
        for t in (0.0, 3.21, 59.0):
            np.testing.assert_array_equal(np.concatenate(fleet.wind_force_torque(t)),
                                          np.concatenate(wind.force_torque(t)))
    np.testing.assert_allclose(wind_from_config({"model": "paper", "torque_scale": [1, 1, 0.3]})
                               .force_torque(0.0)[1], [0.1, 0.0, 0.15])


@pytest.mark.parametrize("cfg,path", [
    ({"model": "hurricane"}, "wind.model"),
    ({"model": "paper", "torque_scale": [1, 1]}, "wind.torque_scale"),
    ({"model": "paper", "speed_m_s": 3}, "wind.speed_m_s"),
    ({"model": "gusts", "seed": 1.5}, "wind.seed"),
    ({"model": "dryden_like", "correlation_time_s": -1.0}, "wind.correlation_time_s"),
])
def test_that_bad_wind_config_fails_with_its_key_path(cfg, path):
    with pytest.raises(ConfigError) as info:
        wind_from_config(cfg)
    assert str(info.value).startswith(path)


def test_that_tabulated_models_are_seeded_and_have_the_requested_statistics():
    a = dryden_like_wind(seed=5, horizon_s=600.0, correlation_time_s=2.0)
    b = dryden_like_wind(seed=5, horizon_s=600.0, correlation_time_s=2.0)
    c = dryden_like_wind(seed=6, horizon_s=600.0, correlation_time_s=2.0)
    np.testing.assert_array_equal(a.table, b.table)
    assert not np.array_equal(a.table, c.table)
    np.testing.assert_allclose(a.table.std(axis=0), [0.5, 0.5, 0.2, 0.02, 0.02, 0.02], rtol=0.2)
    g1, g2 = gust_wind(seed=1, horizon_s=120.0), gust_wind(seed=1, horizon_s=120.0)
    np.testing.assert_array_equal(g1.table, g2.table)
    assert np.abs(g1.table).max() > 0.05
    # linear interpolation between table rows
    f_mid = g1.force_torque(0.005 + 10.0)[0]
    np.testing.assert_allclose(f_mid, 0.5 * (g1.table[1000, :3] + g1.table[1001, :3]))


def _hover_under(wind, seconds):
    fleet = Fleet(PARAMS, wind, [[0.0, 0.0, 30.0]], [0.0])
    fleet.set_state(0, VehicleState(0.0, np.array([0.0, 0.0, 30.0]), np.zeros(3), np.zeros(3),
                                    np.zeros(3), np.full(4, PARAMS.hover_thrust_per_motor_n)))
    fleet.set_setpoint(0, PARAMS.mass_kg * PARAMS.gravity_m_s2, np.zeros(3), ATTITUDE)
    yaw, motor_min, yaw_torque, collective = [], [], [], []
    m = mixer_matrix(PARAMS)
    for _ in range(int(seconds * 100)):
        fleet.step(10)
        st = fleet.state(0)
        yaw.append(st.euler_rad[2])
        motor_min.append(fleet.motor_command_n(0).min())
        u = m @ st.motor_thrust_n
        yaw_torque.append(u[3])
        collective.append(u[0])
    return (np.degrees(np.unwrap(yaw)), np.array(motor_min), np.array(yaw_torque),
            np.array(collective))


def test_that_the_paper_yaw_torque_saturates_the_f450_rotors_and_yaw_is_lost():
    # F450: 4 kappa T_hover = 4 * 0.016 m * 3.92 N = 0.251 N m, half the paper's 0.5 N m.
    assert PARAMS.max_yaw_torque_at_hover_n_m == pytest.approx(0.25088)
    assert PARAMS.max_yaw_torque_at_hover_n_m < 0.5
    yaw, motor_min, yaw_torque, collective = _hover_under(paper_wind(), 12.0)
    assert np.abs(yaw).max() > 90.0                       # yaw is not held
    assert np.mean(motor_min == 0.0) > 0.3                # motors pinned at their lower limit
    # the rotors never deliver more yaw torque than the F450 can, and the collective is kept
    assert np.abs(yaw_torque).max() <= PARAMS.max_yaw_torque_at_hover_n_m + 1e-3
    np.testing.assert_allclose(collective, PARAMS.mass_kg * PARAMS.gravity_m_s2, rtol=1e-3)
    # with the yaw disturbance scaled to 0.15 N m (inside the authority) yaw is held
    yaw, motor_min, _, _ = _hover_under(paper_wind(torque_scale=[1.0, 1.0, 0.3]), 12.0)
    assert np.abs(yaw).max() < 5.0
    assert motor_min.min() > 0.0


@pytest.mark.parametrize("wind", [paper_wind(torque_scale=[1.0, 1.0, 0.3]),
                                  gust_wind(seed=3, horizon_s=60.0),
                                  dryden_like_wind(seed=4, horizon_s=60.0)],
                         ids=["paper", "gusts", "dryden_like"])
def test_that_the_plant_s_wind_samples_are_the_wind_model_s_values(wind):
    """`wind_samples` (the plant's three samples a step) agrees with `wind_eval` sample by sample.

    The paper's sinusoids are rotated from an anchor, not evaluated: 200 samples (three anchors)
    20 minutes into a flight stay within 2e-13 N of the direct values, whose own time argument
    t0 + j h is rounded to 2.3e-13 s there; tabulated models are evaluated (to 1e-14 N: the
    compiled t0 + j h may be fused into one rounding).
    """
    from sim_bridge.dynamics.wind import wind_eval, wind_samples

    t0, h = 1234.5678 if wind.name == "paper" else 1.0, 0.0005
    got = np.empty((200, 6))
    wind_samples(wind.kind_code, wind.params, wind.table, t0, h, got)
    want = np.empty((200, 6))
    for j in range(200):
        wind_eval(wind.kind_code, wind.params, wind.table, t0 + j * h, want[j])
    assert np.abs(want).max() > 0.05
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-13 if wind.name == "paper" else 1e-14)
