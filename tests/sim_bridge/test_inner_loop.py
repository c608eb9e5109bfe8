"""Tier-1 tests of the simulated inner loop: step tracking (AIFTSMC and PX4 PID), the
reaching law against Lemma 1, the eq. (2) allocator's desaturation priorities, rates mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.autopilot.inner_loop import (
    M_K1,
    M_K2,
    MEM_WIDTH,
    InnerLoopConfig,
    aiftsmc_torque,
    allocate,
    reset_memory,
)
from sim_bridge.dynamics import ATTITUDE, DISARMED, RATES, Fleet, QuadrotorParams, VehicleState
from sim_bridge.dynamics.mixer import inverse_mixer_matrix, mixer_matrix
from sim_bridge.dynamics.wind import constant_wind, no_wind

PARAMS = QuadrotorParams()
WEIGHT_N = PARAMS.mass_kg * PARAMS.gravity_m_s2


def _hovering_fleet(inner_loop=None, wind=None):
    fleet = Fleet(PARAMS, wind or no_wind(), [[0.0, 0.0, 10.0]], [0.0], inner_loop)
    fleet.set_state(0, VehicleState(0.0, np.array([0.0, 0.0, 10.0]), np.zeros(3), np.zeros(3),
                                    np.zeros(3), np.full(4, PARAMS.hover_thrust_per_motor_n)))
    fleet.set_setpoint(0, WEIGHT_N, np.zeros(3), ATTITUDE)
    return fleet


def _step_response(kind, axis, step_deg, duration_s):
    fleet = _hovering_fleet(InnerLoopConfig(kind=kind))
    target = np.zeros(3)
    target[axis] = math.radians(step_deg)
    fleet.set_setpoint(0, WEIGHT_N, target, ATTITUDE)
    n = int(round(duration_s / fleet.dt_s))
    angle = np.empty(n)
    for k in range(n):
        fleet.step(1)
        angle[k] = fleet.states[0, 6 + axis]
    return np.arange(1, n + 1) * fleet.dt_s, np.degrees(angle)


# Stated settling times (to within 1 deg of a 10 deg step, staying there):
#   AIFTSMC: 0.3 s (filter 25 rad/s + surface c2/c1 = 8 1/s + k1 = 15 1/s);
#   PX4 PID: 0.5 s roll/pitch (MC_ROLL_P 6.5 outer loop); yaw 3.5 s with ~22 % overshoot
#   (MC_YAW_P 2.8 over a yaw-rate loop of only ~3 1/s: the F450's small yaw authority).
@pytest.mark.parametrize("kind,axis,settle_s,peak_deg", [
    ("aiftsmc", 0, 0.3, 12.0), ("aiftsmc", 1, 0.3, 12.0), ("aiftsmc", 2, 0.5, 12.0),
    ("px4_pid", 0, 0.5, 12.0), ("px4_pid", 1, 0.5, 12.0), ("px4_pid", 2, 3.5, 12.5),
])
def test_that_inner_loop_tracks_a_10_degree_step_with_hover_thrust(kind, axis, settle_s,
                                                                   peak_deg):
    t, angle = _step_response(kind, axis, 10.0, settle_s + 1.0)
    after = angle[t >= settle_s]
    assert np.all(np.abs(after - 10.0) < 1.0), (after.min(), after.max())
    assert angle.max() < peak_deg


def test_that_aiftsmc_reaching_law_meets_lemma_1_time_bound():
    # Perfect actuation (torque applied directly), literal sig, fixed gains (rho = 0), constant
    # eta_d = 0: then s' = -k1 s - k2 |s|^lam sgn(s) exactly, and Lemma 1 / eq. (23) gives
    # T = 1/(k1 (1 - lam)) ln(1 + k1 |s0|^(1-lam) / k2) (V = s^2/2).
    k1, k2, lam = 4.0, 3.0, 0.5
    cfg_obj = InnerLoopConfig(smooth_sig=False, bounded_gains=False, lam=(lam,) * 3,
                              rho1=(0.0,) * 3, rho2=(0.0,) * 3, k1_init=(k1,) * 3,
                              k2_init=(k2,) * 3)
    cfg = cfg_obj.to_array(PARAMS)
    par = PARAMS.to_array()
    x = np.zeros(16)
    x[6:9] = [0.3, -0.2, 0.4]
    x[9:12] = [1.0, -0.5, 0.8]    # non-zero rates exercise the gyroscopic/drag cancellation
    mem = np.zeros(MEM_WIDTH)
    reset_memory(mem, x, cfg)
    zeros = np.zeros(3)
    tau = np.empty(3)
    j = np.array(PARAMS.inertia_kg_m2)
    kr = np.array(PARAMS.drag_rot_n_m_s2)
    dt = 2e-5
    s0 = None
    reached = np.full(3, np.nan)
    t = 0.0
    while t < 1.5 and np.any(np.isnan(reached)):
        aiftsmc_torque(x, zeros, zeros, zeros, par, cfg, mem, dt, True, tau)
        s = mem[21:24].copy()
        if s0 is None:
            s0 = s.copy()
        reached[np.isnan(reached) & (np.abs(s) < 1e-4 * np.abs(s0))] = t
        p, q, r = x[9:12]
        gyro = np.array([(j[1] - j[2]) * q * r, (j[2] - j[0]) * p * r, (j[0] - j[1]) * p * q])
        acc = (gyro - kr * x[9:12] * np.abs(x[9:12]) + tau) / j
        x[9:12] += dt * acc
        x[6:9] += dt * x[9:12]
        t += dt
    bound = np.log(1.0 + k1 * np.abs(s0) ** (1.0 - lam) / k2) / (k1 * (1.0 - lam))
    assert np.all(np.isfinite(reached))
    assert np.all(reached <= bound * 1.01), (reached, bound)
    assert np.all(reached >= bound * 0.95)      # the bound is tight for this scalar law


def test_that_allocation_is_the_exact_inverse_of_eq2_without_saturation():
    par = PARAMS.to_array()
    u = np.array([WEIGHT_N, 0.3, -0.2, 0.05])
    out = np.empty(4)
    allocate(u[0], u[1:], par, out)
    np.testing.assert_allclose(out, inverse_mixer_matrix(PARAMS) @ u, rtol=1e-12)
    np.testing.assert_allclose(mixer_matrix(PARAMS) @ out, u, rtol=1e-12)


def test_that_allocation_keeps_collective_and_roll_pitch_before_yaw():
    par = PARAMS.to_array()
    tmax = PARAMS.max_thrust_per_motor_n
    u = np.array([WEIGHT_N, 0.4, -0.3, 0.5])         # yaw 0.5 N m: far beyond authority
    out = np.empty(4)
    allocate(u[0], u[1:], par, out)
    got = mixer_matrix(PARAMS) @ out
    assert np.all(out >= 0.0) and np.all(out <= tmax)
    np.testing.assert_allclose(got[:3], u[:3], rtol=1e-12)
    assert 0.0 < got[3] < u[3]
    assert min(out) == pytest.approx(0.0, abs=1e-12) or max(out) == pytest.approx(tmax)
    # pure yaw at hover: limited to the F450's 4 kappa min(T_h, T_max - T_h)
    allocate(WEIGHT_N, np.array([0.0, 0.0, 0.5]), par, out)
    assert (mixer_matrix(PARAMS) @ out)[3] == pytest.approx(PARAMS.max_yaw_torque_at_hover_n_m)


def test_that_upper_saturation_lowers_collective_rather_than_roll_pitch():
    par = PARAMS.to_array()
    tmax = PARAMS.max_thrust_per_motor_n
    out = np.empty(4)
    allocate(4 * tmax, np.array([1.0, 0.0, 0.0]), par, out)
    got = mixer_matrix(PARAMS) @ out
    assert got[1] == pytest.approx(1.0)
    assert got[0] < 4 * tmax and np.all(out <= tmax + 1e-12)
    # lower saturation: thrust is never raised, roll is scaled down instead
    allocate(1.0, np.array([1.0, 0.0, 0.0]), par, out)
    got = mixer_matrix(PARAMS) @ out
    assert got[0] == pytest.approx(1.0) and 0.0 < got[1] < 1.0 and np.all(out >= 0.0)


def test_that_rates_mode_tracks_a_body_rate_setpoint():
    fleet = _hovering_fleet()
    fleet.set_setpoint(0, WEIGHT_N, np.array([1.0, 0.0, 0.0]), RATES)
    fleet.step(300)            # PX4-like PI rate loop: ~7 % overshoot, slow integral settle
    assert fleet.states[0, 9] == pytest.approx(1.0, abs=0.1)
    fleet.step(1200)
    assert fleet.states[0, 9] == pytest.approx(1.0, abs=0.03)
    assert abs(fleet.states[0, 10]) < 0.01


def test_that_disarmed_commands_zero_motor_thrust():
    fleet = _hovering_fleet()
    fleet.set_setpoint(0, WEIGHT_N, np.zeros(3), DISARMED)
    fleet.step(300)
    np.testing.assert_array_equal(fleet.motor_command_n(0), 0.0)
    assert np.all(fleet.state(0).motor_thrust_n < 0.001 * PARAMS.hover_thrust_per_motor_n)


def test_that_paper_adaptive_gains_only_grow_while_bounded_gains_stay_bounded():
    wind = constant_wind([0.0, 0.0, 0.0], [0.1, 0.1, 0.05])
    finals = {}
    for name, cfg in (("paper", InnerLoopConfig.paper_literal()),
                      ("bounded", InnerLoopConfig(k1_max=16.0, k2_max=6.0))):
        fleet = _hovering_fleet(cfg, wind)
        history = []
        for _ in range(20):
            fleet.step(250)
            d = fleet.inner_loop_diagnostics(0)
            history.append(np.concatenate([d["k1_hat"], d["k2_hat"]]))
        history = np.array(history)
        finals[name] = history[-1]
        if name == "paper":
            assert np.all(np.diff(history, axis=0) >= 0.0)
        else:
            assert np.all(history[:, :3] <= 16.0) and np.all(history[:, 3:] <= 6.0)
    assert np.all(finals["paper"][:3] > 15.0)


def test_that_inner_loop_config_rejects_bad_values():
    with pytest.raises(ValueError, match="kind"):
        InnerLoopConfig(kind="lqr")
    with pytest.raises(ValueError, match="alpha"):
        InnerLoopConfig(alpha=(1.2, 0.2, 0.2))
    cfg = InnerLoopConfig.paper_literal()
    assert cfg.lam == (1.2, 1.2, 1.2) and not cfg.smooth_sig and not cfg.bounded_gains
    a = cfg.to_array(PARAMS)
    assert math.isinf(a[31]) and a[28] == 0.0
    assert M_K1 < M_K2 < MEM_WIDTH
