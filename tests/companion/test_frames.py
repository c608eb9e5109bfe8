"""Frame helpers: round trips and known attitudes (PX4 / ROS frame_transforms conventions)."""

import math

import numpy as np
import pytest

from companion import frames

RNG = np.random.default_rng(7)


def test_that_enu_ned_vector_maps_round_trip_and_swap_axes():
    v = RNG.normal(size=(20, 3))
    for row in v:
        np.testing.assert_allclose(frames.ned_to_enu(frames.enu_to_ned(row)), row, atol=0)
        np.testing.assert_allclose(frames.frd_to_flu(frames.flu_to_frd(row)), row, atol=0)
    np.testing.assert_allclose(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(frames.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])


@pytest.mark.parametrize("enu_deg, ned_deg", [
    ((0, 0, 0), (0, 0, 90)),
    ((0, 0, 30), (0, 0, 60)),
    ((5, -7, 100), (5, 7, -10)),
])
def test_that_enu_euler_maps_to_the_documented_ned_euler(enu_deg, ned_deg):
    got = frames.euler_enu_to_ned(*np.radians(enu_deg))
    np.testing.assert_allclose(np.degrees(got), ned_deg, atol=1e-9)
    # the quaternion path agrees with the Euler shortcut
    q_enu = frames.euler_zyx_to_quat(*np.radians(enu_deg))
    q_ned = frames.q_flu2enu_to_q_frd2ned(q_enu)
    np.testing.assert_allclose(np.degrees(frames.quat_to_euler_zyx(q_ned)), ned_deg, atol=1e-9)


def test_that_quaternion_frame_conversion_round_trips_for_random_attitudes():
    for _ in range(200):
        roll, pitch = RNG.uniform(-1.2, 1.2, size=2)
        yaw = RNG.uniform(-math.pi, math.pi)
        q = frames.quat_normalize(frames.euler_zyx_to_quat(roll, pitch, yaw))
        back = frames.q_frd2ned_to_q_flu2enu(frames.q_flu2enu_to_q_frd2ned(q))
        np.testing.assert_allclose(back, q, atol=1e-12)
        r2 = frames.quat_to_euler_zyx(q)
        np.testing.assert_allclose(r2, (roll, pitch, yaw), atol=1e-9)


def test_that_rotation_matrices_of_converted_quaternions_agree_with_static_maps():
    q_enu = frames.euler_zyx_to_quat(0.1, -0.2, 0.7)
    r_flu2enu = frames.quat_to_rotmat(q_enu)
    r_frd2ned = frames.quat_to_rotmat(frames.q_flu2enu_to_q_frd2ned(q_enu))
    v_frd = RNG.normal(size=3)
    via_core = frames.enu_to_ned(r_flu2enu @ frames.frd_to_flu(v_frd))
    np.testing.assert_allclose(r_frd2ned @ v_frd, via_core, atol=1e-12)


def test_that_observed_px4_roll_quaternion_is_a_positive_roll():
    # recorded on PX4 SITL: q=[0.98481,0.17365,0,0] gave ATTITUDE roll +19.9 deg in NED/FRD.
    roll_ned, pitch_ned, _ = frames.quat_to_euler_zyx(np.array([0.98481, 0.17365, 0.0, 0.0]))
    assert math.degrees(roll_ned) == pytest.approx(20.0, abs=0.05)
    # In the core's ENU/FLU frame the same attitude is still a positive roll (FLU y = -FRD y,
    # z = -z, so rotation about x keeps its sign) with yaw pi/2 (nose North).
    q_core = frames.q_frd2ned_to_q_flu2enu(np.array([0.98481, 0.17365, 0.0, 0.0]))
    roll, pitch, yaw = frames.quat_to_euler_zyx(q_core)
    assert math.degrees(roll) == pytest.approx(20.0, abs=0.05)
    assert math.degrees(yaw) == pytest.approx(90.0, abs=1e-6)


def test_that_positive_enu_pitch_tilts_thrust_towards_plus_x():
    r = frames.euler_zyx_to_rotmat(0.0, 0.1, 0.0)
    assert r[0, 2] > 0  # eq. (1): x'' ~ c(phi) s(theta) c(psi) u_z
    r = frames.euler_zyx_to_rotmat(0.1, 0.0, 0.0)
    assert r[1, 2] < 0  # y'' ~ -s(phi) c(psi) u_z at psi = 0


def test_that_euler_rates_and_body_rates_invert():
    for _ in range(50):
        eul = np.array([*RNG.uniform(-0.8, 0.8, size=2), RNG.uniform(-3, 3)])
        rates = RNG.normal(size=3)
        body = frames.euler_rates_to_body_rates(eul, rates)
        np.testing.assert_allclose(frames.body_rates_to_euler_rates(eul, body), rates, atol=1e-12)


def test_that_geodetic_enu_round_trip_is_exact_to_micrometres():
    origin = (47.397742, 8.545594, 488.0)
    for _ in range(20):
        p = RNG.uniform(-500, 500, size=3)
        lat, lon, alt = frames.enu_to_geodetic(p, *origin)
        np.testing.assert_allclose(frames.geodetic_to_enu(lat, lon, alt, *origin), p, atol=1e-6)
    # 0.00005 deg of latitude is about 5.56 m North (two PX4 SIH instances that far apart
    # were recorded 5.52 m apart; their estimators add a few cm).
    north = frames.geodetic_to_enu(origin[0] + 0.00005, origin[1], origin[2], *origin)
    assert north[1] == pytest.approx(5.56, abs=0.01)
    assert abs(north[0]) < 1e-6


def test_that_a_zero_quaternion_is_refused():
    with pytest.raises(ValueError, match="no direction"):
        frames.quat_normalize(np.zeros(4))
