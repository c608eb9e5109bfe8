"""The braking setpoint streamed while PX4 takes an airborne vehicle over
(companion/offboard/takeover.py): it decelerates the vehicle, bounded, and is level on a
stale velocity."""

from __future__ import annotations

import math

import pytest

from companion.formation.position import accel_from_thrust_attitude
from companion.offboard.takeover import (
    BRAKE_GAIN_PER_S,
    BRAKE_MAX_TILT_RAD,
    BRAKE_MAX_VELOCITY_AGE_S,
    brake_setpoint,
)

G = 9.81
HOVER = 0.5


def _accel(thrust_norm, euler):
    # normalized thrust is linear in specific force with HOVER <-> 1 g (mass 1 kg)
    return accel_from_thrust_attitude(thrust_norm / HOVER * G, euler, 1.0, G)


@pytest.mark.parametrize("yaw_deg", [0.0, 37.0, -120.0, 180.0])
@pytest.mark.parametrize("vel", [(0.8, 0.0, 0.0), (0.0, -0.6, 0.0), (0.5, 0.4, 0.3),
                                 (-0.2, 0.7, -0.5)])
def test_that_the_setpoint_decelerates_against_the_velocity(yaw_deg, vel):
    yaw = math.radians(yaw_deg)
    thrust, euler = brake_setpoint(vel, 0.05, yaw, HOVER, G)
    assert euler[2] == yaw
    ax, ay, az = _accel(thrust, euler)
    assert ax == pytest.approx(-BRAKE_GAIN_PER_S * vel[0], abs=1e-9)
    assert ay == pytest.approx(-BRAKE_GAIN_PER_S * vel[1], abs=1e-9)
    assert az == pytest.approx(-1.0 * vel[2], abs=1e-9)      # damps climb and sink


def test_that_the_tilt_is_bounded_for_a_fast_vehicle():
    thrust, (roll, pitch, _) = brake_setpoint((6.0, -4.0, 0.0), 0.0, 0.3, HOVER, G)
    tilt = math.acos(math.cos(roll) * math.cos(pitch))
    assert tilt == pytest.approx(BRAKE_MAX_TILT_RAD, abs=1e-9)
    ax, ay, az = _accel(thrust, (roll, pitch, 0.3))
    assert az == pytest.approx(0.0, abs=1e-9)                  # still holds its height
    assert ax < 0.0 and ay > 0.0 and ax / ay == pytest.approx(-6.0 / 4.0)


@pytest.mark.parametrize("vel, age", [(None, 0.0),
                                      ((1.0, 0.0, 0.0), BRAKE_MAX_VELOCITY_AGE_S + 0.01),
                                      ((1.0, 0.0, 0.0), math.inf),
                                      ((float("nan"), 0.0, 0.0), 0.0)])
def test_that_an_unknown_or_stale_velocity_gives_the_level_hover_setpoint(vel, age):
    assert brake_setpoint(vel, age, 1.2, HOVER, G) == (HOVER, (0.0, 0.0, 1.2))


def test_that_a_vehicle_at_rest_gets_the_level_hover_setpoint():
    thrust, euler = brake_setpoint((0.0, 0.0, 0.0), 0.0, 0.7, HOVER, G)
    assert thrust == pytest.approx(HOVER) and euler == pytest.approx((0.0, 0.0, 0.7))
