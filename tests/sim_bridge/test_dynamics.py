"""Tier-1 tests of the eq. (1) plant: state packing, eq. (2) mixer, equilibrium, free fall,
ground contact, RHS against an independent NumPy implementation, motor lag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.autopilot.inner_loop import InnerLoopConfig
from sim_bridge.dynamics import (
    ATTITUDE,
    DISARMED,
    Fleet,
    QuadrotorParams,
    VehicleState,
    pack,
    unpack,
)
from sim_bridge.dynamics.mixer import (
    SIGN_SPIN,
    inverse_mixer_matrix,
    mix,
    mixer_matrix,
    omega_bar,
    unmix,
)
from sim_bridge.dynamics.quadrotor import eq1_rhs
from sim_bridge.dynamics.wind import constant_wind, no_wind

PARAMS = QuadrotorParams()


def _hovering_fleet(params=PARAMS, wind=None, z_m=5.0, inner_loop=None, n=1):
    pos = np.zeros((n, 3))
    pos[:, 0] = 3.0 * np.arange(n)
    pos[:, 2] = z_m
    fleet = Fleet(params, wind or no_wind(), pos, np.zeros(n), inner_loop)
    for i in range(n):
        fleet.set_state(i, VehicleState(0.0, pos[i], np.zeros(3), np.zeros(3), np.zeros(3),
                                        np.full(4, params.hover_thrust_per_motor_n)))
        fleet.set_setpoint(i, params.mass_kg * params.gravity_m_s2, np.zeros(3), ATTITUDE)
    return fleet


def test_that_pack_and_unpack_round_trip():
    rng = np.random.default_rng(1)
    st = VehicleState(1.25, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3),
                      rng.normal(size=3), rng.uniform(0, 8, size=4), landed=True)
    back = unpack(pack(st), st.t_s, st.landed)
    for name in ("pos_enu_m", "vel_enu_m_s", "euler_rad", "euler_rate_rad_s", "motor_thrust_n"):
        np.testing.assert_array_equal(getattr(back, name), getattr(st, name))
    assert back.t_s == st.t_s and back.landed is True
    row = pack(st)
    np.testing.assert_array_equal(pack(unpack(row, 0.0)), row)


def test_that_mixing_after_inverse_mixing_is_identity():
    m, m_inv = mixer_matrix(PARAMS), inverse_mixer_matrix(PARAMS)
    np.testing.assert_allclose(m @ m_inv, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(m_inv @ m, np.eye(4), atol=1e-12)
    par = PARAMS.to_array()
    rng = np.random.default_rng(2)
    for _ in range(20):
        u = rng.normal(size=4) * [10.0, 0.5, 0.5, 0.05]
        t, u_back = np.empty(4), np.empty(4)
        unmix(u, par, t)
        mix(t, par, u_back)
        np.testing.assert_allclose(u_back, u, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(t, m_inv @ u, rtol=1e-12, atol=1e-14)


def test_that_mixer_signs_are_those_of_eq2():
    # Each column of eq. (2): [1, +-l, +-l, +-kappa] in the printed motor order.
    l, k = PARAMS.arm_length_m, PARAMS.yaw_moment_coeff_m
    expected = np.array([[1, 1, 1, 1], [-l, l, l, -l], [l, -l, l, -l], [-k, -k, k, k]])
    np.testing.assert_array_equal(mixer_matrix(PARAMS), expected)


def test_that_hover_is_an_equilibrium_with_the_hover_motor_thrusts():
    x = np.zeros(16)
    x[0:3] = [1.0, -2.0, 5.0]
    x[8] = 0.7
    t_h = PARAMS.hover_thrust_per_motor_n
    x[12:16] = t_h
    dx = np.empty(16)
    eq1_rhs(x, np.full(4, t_h), np.zeros(6), PARAMS.to_array(), dx)
    np.testing.assert_allclose(dx, 0.0, atol=1e-9)
    # and the closed loop keeps it there
    fleet = _hovering_fleet()
    fleet.step(2000)
    st = fleet.state(0)
    np.testing.assert_allclose(st.pos_enu_m, [0.0, 0.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(st.motor_thrust_n, t_h, atol=1e-9)


@pytest.mark.parametrize("drag", [0.0, 0.25])
def test_that_vehicle_free_falls_under_zero_thrust(drag):
    params = QuadrotorParams(drag_trans_n_s_m=(drag, drag, drag))
    fleet = Fleet(params, no_wind(), [[0.0, 0.0, 20.0]], [0.0])   # DISARMED, motors off
    fleet.step(1000)
    z = fleet.state(0).pos_enu_m[2]
    g, t = params.gravity_m_s2, 1.0
    if drag == 0.0:
        expected = 20.0 - 0.5 * g * t * t
    else:
        a = drag / params.mass_kg
        expected = 20.0 - g / a * t + g / a**2 * (1.0 - math.exp(-a * t))
    assert z == pytest.approx(expected, abs=1e-9)
    assert not fleet.landed(0)
    np.testing.assert_allclose(fleet.accel_enu_m_s2(0)[:2], 0.0, atol=1e-12)


def test_that_vehicle_does_not_sink_below_ground_and_is_detected_landed_then_takes_off():
    fleet = Fleet(PARAMS, no_wind(), [[0.5, 0.5, 0.3]], [0.2])
    fleet.step(1500)
    st = fleet.state(0)
    assert st.pos_enu_m[2] == 0.0 and st.landed
    np.testing.assert_array_equal(st.vel_enu_m_s, 0.0)
    assert fleet.states[:, 2].min() >= 0.0
    # thrust just below weight: still landed
    w = PARAMS.mass_kg * PARAMS.gravity_m_s2
    fleet.set_setpoint(0, 0.95 * w, np.zeros(3), ATTITUDE)
    fleet.step(500)
    assert fleet.landed(0) and fleet.state(0).pos_enu_m[2] == 0.0
    # thrust above weight: lifts off
    fleet.set_setpoint(0, 1.2 * w, np.zeros(3), ATTITUDE)
    fleet.step(1000)
    st = fleet.state(0)
    assert not st.landed and st.pos_enu_m[2] > 0.1
    fleet.set_setpoint(0, 0.0, np.zeros(3), DISARMED)
    fleet.step(3000)
    assert fleet.landed(0) and fleet.state(0).pos_enu_m[2] == 0.0


def _eq1_numpy(x, wind6, p: QuadrotorParams):
    """Straightforward eq. (1) from the paper with rotation matrices (written independently)."""
    phi, th, psi = x[6:9]
    rates = x[9:12]
    t = x[12:16]
    rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    r_body2enu = rz @ ry @ rx
    u = mixer_matrix(p) @ t
    om_bar = SIGN_SPIN @ np.sqrt(t / p.thrust_coeff_n_s2)
    m, (jx, jy, jz), jr = p.mass_kg, p.inertia_kg_m2, p.rotor_inertia_kg_m2
    acc = (r_body2enu @ np.array([0, 0, u[0]]) - np.array(p.drag_trans_n_s_m) * x[3:6]
           + wind6[:3]) / m - np.array([0, 0, p.gravity_m_s2])
    dp, dq, dr = rates
    kr = np.array(p.drag_rot_n_m_s2)
    gyro = np.array([(jy - jz) * dq * dr - jr * dq * om_bar,
                     (jz - jx) * dp * dr + jr * dp * om_bar,
                     (jx - jy) * dp * dq])
    ang = (gyro - kr * rates * np.abs(rates) + u[1:] + wind6[3:]) / np.array([jx, jy, jz])
    return np.concatenate([x[3:6], acc, rates, ang])


def test_that_eq1_rhs_equals_an_independent_numpy_implementation():
    rng = np.random.default_rng(3)
    par = PARAMS.to_array()
    for _ in range(10):
        x = np.concatenate([rng.normal(size=3), rng.normal(size=3) * 3,
                            rng.uniform(-0.6, 0.6, 2), rng.uniform(-3, 3, 1),
                            rng.normal(size=3) * 2, rng.uniform(0.5, 8.0, 4)])
        wind6 = rng.normal(size=6) * [0.5, 0.5, 0.5, 0.1, 0.1, 0.3]
        cmd = rng.uniform(0, 8, 4)
        dx = np.empty(16)
        eq1_rhs(x, cmd, wind6, par, dx)
        np.testing.assert_allclose(dx[:12], _eq1_numpy(x, wind6, PARAMS), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dx[12:], (cmd - x[12:]) / PARAMS.motor_time_constant_s)
    assert omega_bar(np.array([4.0, 4.0, 1.0, 1.0]), par) == pytest.approx(
        2 * (math.sqrt(4.0 / PARAMS.thrust_coeff_n_s2) - math.sqrt(1.0 / PARAMS.thrust_coeff_n_s2)))


def test_that_motor_lag_time_constant_is_recovered_from_a_step_response():
    # On the ground (landed, level, rates zero) every controller torque is zero, so each motor
    # sees a clean step of thrust_n / 4 from 0.
    fleet = Fleet(PARAMS, no_wind(), [[0.0, 0.0, 0.0]], [0.0], InnerLoopConfig())
    cmd = 2.0
    fleet.set_setpoint(0, 4 * cmd, np.zeros(3), ATTITUDE)
    thrust = []
    for _ in range(200):
        fleet.step(1)
        thrust.append(fleet.state(0).motor_thrust_n.copy())
    thrust = np.array(thrust)
    np.testing.assert_allclose(thrust, thrust[:, :1] * np.ones((1, 4)), atol=1e-12)
    t = np.arange(1, 201) * fleet.dt_s
    level = 1.0 - math.exp(-1.0)
    k = int(np.argmax(thrust[:, 0] >= level * cmd))
    # linear interpolation of the 63.2 % crossing
    t_cross = t[k - 1] + ((level * cmd - thrust[k - 1, 0]) / (thrust[k, 0] - thrust[k - 1, 0])
                          * fleet.dt_s)
    assert t_cross == pytest.approx(PARAMS.motor_time_constant_s, rel=1e-3)
    assert fleet.landed(0)


def test_that_per_motor_thrust_never_exceeds_the_limit_under_a_huge_demand():
    fleet = _hovering_fleet()
    fleet.set_setpoint(0, 1000.0, np.radians([30.0, -20.0, 90.0]), ATTITUDE)
    tmax = PARAMS.max_thrust_per_motor_n
    for _ in range(50):
        fleet.step(10)
        assert np.all(fleet.motor_command_n(0) <= tmax) and np.all(fleet.motor_command_n(0) >= 0)
        assert np.all(fleet.state(0).motor_thrust_n <= tmax + 1e-12)


def test_that_vehicles_are_independent_and_the_states_view_is_read_only():
    fleet = _hovering_fleet(n=3)
    fleet.set_setpoint(1, 18.0, np.radians([5.0, 0.0, 0.0]), ATTITUDE)
    fleet.step(500)
    s = fleet.states
    np.testing.assert_array_equal(s[0, 3:], s[2, 3:])
    assert abs(s[1, 6]) > 0.01
    with pytest.raises(ValueError):
        s[0, 0] = 1.0
    alone = _hovering_fleet()
    alone.set_setpoint(0, 18.0, np.radians([5.0, 0.0, 0.0]), ATTITUDE)
    alone.step(500)
    np.testing.assert_allclose(alone.states[0, 3:], s[1, 3:], atol=1e-12)


def test_that_params_reject_bad_values():
    with pytest.raises(ValueError, match="mass_kg"):
        QuadrotorParams(mass_kg=-1.6)
    with pytest.raises(ValueError, match="max_thrust_per_motor_n"):
        QuadrotorParams(max_thrust_per_motor_n=3.0)
    assert PARAMS.hover_throttle == pytest.approx(0.49)


def test_that_wind_force_and_torque_enter_eq1_as_printed():
    wind = constant_wind([1.0, -0.5, 0.2], [0.05, -0.02, 0.01])
    fleet = Fleet(PARAMS, wind, [[0.0, 0.0, 50.0]], [0.0])   # disarmed, motors off
    fleet.step(1)
    a = fleet.kinematic_accel_enu_m_s2(0)
    np.testing.assert_allclose(a, np.array([1.0, -0.5, 0.2]) / PARAMS.mass_kg
                               - [0, 0, PARAMS.gravity_m_s2], rtol=1e-3)
    rates = fleet.state(0).euler_rate_rad_s
    np.testing.assert_allclose(rates / fleet.dt_s, np.array([0.05, -0.02, 0.01])
                               / np.array(PARAMS.inertia_kg_m2), rtol=1e-3)


def test_that_set_setpoint_rejects_bad_input_and_clamps_thrust():
    fleet = Fleet(PARAMS, no_wind(), [[0.0, 0.0, 0.0]], [0.0])
    with pytest.raises(ValueError, match="mode"):
        fleet.set_setpoint(0, 10.0, np.zeros(3), 7)
    with pytest.raises(ValueError, match="finite"):
        fleet.set_setpoint(0, float("nan"), np.zeros(3))
    fleet.set_setpoint(0, 1e6, np.zeros(3))
    fleet.step(1)
    assert np.all(fleet.motor_command_n(0) == PARAMS.max_thrust_per_motor_n)


def _rigid_numpy(s, cmd, wind6, params):
    """The ``px4`` plant's rigid body, written independently: rotation matrix, q' = q (0, w) / 2."""
    from flightcore import frames

    q = np.asarray(s[6:10])
    w = np.asarray(s[10:13])
    t = np.asarray(s[13:17])
    rot = frames.quat_to_rotmat(q)
    u = mixer_matrix(params) @ t
    acc = (rot[:, 2] * u[0] - np.array(params.drag_trans_n_s_m) * s[3:6] + wind6[:3])
    acc = acc / params.mass_kg - [0.0, 0.0, params.gravity_m_s2]
    qdot = 0.5 * frames.quat_mul(q, np.concatenate([[0.0], w]))
    j = np.array(params.inertia_kg_m2)
    spin = omega_bar(t, params.to_array())
    gyro = -np.cross(w, j * w) - np.cross(w, [0.0, 0.0, params.rotor_inertia_kg_m2 * spin])
    drag = (np.array(params.drag_rot_n_m_s2) * w * np.abs(w)
            + np.array(params.drag_rot_lin_n_m_s) * w)
    wdot = (gyro - drag + u[1:] + wind6[3:]) / j
    tdot = (np.asarray(cmd) - t) / params.motor_time_constant_s
    return np.concatenate([s[3:6], acc, qdot, wdot, tdot])


def test_that_the_px4_plant_s_rigid_deriv_equals_an_independent_numpy_implementation():
    from flightcore import frames
    from sim_bridge.dynamics.quadrotor import rigid_constants, rigid_deriv

    rng = np.random.default_rng(5)
    params = QuadrotorParams(drag_rot_lin_n_m_s=(0.01, 0.02, 0.03))
    c = rigid_constants(params.to_array())
    for _ in range(10):
        q = frames.euler_zyx_to_quat(*rng.uniform(-0.7, 0.7, 2), rng.uniform(-3, 3))
        s = np.concatenate([rng.normal(size=3), rng.normal(size=3) * 3, q,
                            rng.normal(size=3) * 2, rng.uniform(0.0, 8.0, 4)])
        s[13] = 0.0                                    # a stopped rotor
        wind6 = rng.normal(size=6) * [0.5, 0.5, 0.5, 0.1, 0.1, 0.3]
        cmd = rng.uniform(0, 8, 4)
        got = rigid_deriv(tuple(s), tuple(cmd), tuple(wind6), c)
        np.testing.assert_allclose(got, _rigid_numpy(s, cmd, wind6, params), rtol=1e-12,
                                   atol=1e-12)


def test_that_euler_of_inverts_the_quaternion_and_rate_conversions():
    from flightcore import frames
    from sim_bridge.dynamics.quadrotor import euler_of, unit_quat

    rng = np.random.default_rng(6)
    for _ in range(20):
        eul = np.array([*rng.uniform(-1.2, 1.2, 2), rng.uniform(-3.1, 3.1)])
        rates = rng.normal(size=3)
        q = unit_quat(*(frames.euler_zyx_to_quat(*eul) * 1.001))
        np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
        body = frames.euler_rates_to_body_rates(eul, rates)
        out = euler_of(*q, *body)
        np.testing.assert_allclose(out[:3], eul, atol=1e-12)
        np.testing.assert_allclose(out[3:6], rates, atol=1e-11)


def test_that_the_px4_plant_sees_a_row_written_between_steps():
    """`set_state` mid-flight is flown from: the kernel rebuilds its quaternion from the row."""
    fleet = _hovering_fleet(inner_loop=InnerLoopConfig(kind="px4"))
    fleet.step(200)
    st = fleet.state(0)
    fleet.set_state(0, VehicleState(0.0, st.pos_enu_m, st.vel_enu_m_s,
                                    np.array([0.3, -0.2, 1.0]), np.array([0.0, 0.0, 0.5]),
                                    st.motor_thrust_n))
    fleet.step(1)
    x = fleet.states[0]
    np.testing.assert_allclose(x[6:9], [0.3, -0.2, 1.0], atol=2e-3)
    np.testing.assert_allclose(x[11], 0.5, atol=0.05)
