"""A rotor that delivers less thrust than commanded (`Fleet(motor_efficiency=...)`, the
campaign's one-rotor thrust loss): no effect at 1, a transient the inner loop then absorbs,
clear errors for bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.autopilot.inner_loop import InnerLoopConfig
from sim_bridge.dynamics import ATTITUDE, Fleet, QuadrotorParams, VehicleState
from sim_bridge.dynamics.wind import no_wind

PARAMS = QuadrotorParams()
WEIGHT_N = PARAMS.mass_kg * PARAMS.gravity_m_s2


def _hover(kind: str, eff=None) -> Fleet:
    fleet = Fleet(PARAMS, no_wind(), [[0.0, 0.0, 10.0]], [0.0], InnerLoopConfig(kind=kind),
                  motor_efficiency=eff)
    fleet.set_state(0, VehicleState(0.0, np.array([0.0, 0.0, 10.0]), np.zeros(3), np.zeros(3),
                                    np.zeros(3), np.full(4, PARAMS.hover_thrust_per_motor_n)))
    fleet.set_setpoint(0, WEIGHT_N, np.array([math.radians(5.0), 0.0, 0.0]), ATTITUDE)
    return fleet


@pytest.mark.parametrize("kind", ["px4", "aiftsmc"])
def test_that_full_efficiency_is_bit_identical_to_no_efficiency(kind):
    a, b = _hover(kind), _hover(kind, np.ones((1, 4)))
    a.step(2000)
    b.step(2000)
    assert np.array_equal(a.states, b.states)


# PX4's rate integrators level it within 3 s; the paper's attitude AIFTSMC (its integral term
# c3 is small) still leans 1.7-2.0 deg after 3 s, slowly shrinking (measured)
@pytest.mark.parametrize("kind,left_deg", [("px4", 1.0), ("aiftsmc", 2.5)])
@pytest.mark.parametrize("motor", [0, 1, 2, 3])
def test_that_a_rotor_losing_30_percent_tilts_the_vehicle_then_the_loop_levels_it(kind, left_deg,
                                                                                  motor):
    eff = np.ones((1, 4))
    eff[0, motor] = 0.7
    ref, hit = _hover(kind), _hover(kind, eff)
    tilt_err = []
    for _ in range(300):                       # 3 s in 10 ms steps
        ref.step(10)
        hit.step(10)
        tilt_err.append(np.degrees(np.abs(hit.states[0, 6:8] - ref.states[0, 6:8])).max())
    tilt_err = np.array(tilt_err)
    assert tilt_err[:50].max() > 0.5           # the loss is felt (first 0.5 s)
    assert tilt_err[-50:].max() < left_deg     # and absorbed (last 0.5 s)
    assert tilt_err[-1] < tilt_err[-50]         # still shrinking


def test_that_bad_efficiencies_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match=r"motor_efficiency: must have shape \(1, 4\)"):
        _hover("px4", np.ones((2, 4)))
    for bad in (0.0, 1.2, math.nan):
        eff = np.ones((1, 4))
        eff[0, 2] = bad
        with pytest.raises(ValueError, match=r"motor_efficiency: every value must be in"):
            _hover("px4", eff)
