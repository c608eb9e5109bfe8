"""The ``px4`` inner loop against PX4 SIH recordings (tests/fixtures/px4_sih), and its PX4
parameters over MAVLink.

Each recorded segment's setpoint sequence is replayed through the plant + ``px4`` inner loop
configured as the same SIH airframe; the shape metrics (rise, overshoot, settling, sine
gain/phase, yaw step, thrust-to-acceleration gain, tilt direction during a yaw turn) must lie
within ``sim_bridge.calibration.TOLERANCES`` of PX4's.  The negative checks show that the
tolerances can fail: the paper's AIFTSMC, the old ``px4_pid`` loop and a mis-set MC_ROLL_P /
MC_YAW_WEIGHT fall outside them.
"""

from __future__ import annotations

import math

import pytest

from sim_bridge.calibration import TOLERANCES, compare, load_fixture, table

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def fixture():
    return load_fixture()


@pytest.mark.parametrize("airframe", ["f450", "default_airframe"])
def test_that_the_px4_inner_loop_matches_px4_sih_within_the_tolerances(fixture, airframe):
    rows = compare(fixture, "px4", airframes=(airframe,))
    checked = [r for r in rows if r.ok is not None]
    assert len(checked) >= 60                      # every segment kind is compared
    bad = [r for r in checked if not r.ok]
    assert not bad, "\n" + table(bad)


def test_that_the_tolerances_are_not_vacuous():
    for group, tol in TOLERANCES.items():
        assert any(v is not None for v in tol.values()), group


def _fails(rows, segment_prefix, metric):
    return [r for r in rows if r.segment.startswith(segment_prefix) and r.metric == metric
            and r.ok is False]


@pytest.mark.parametrize("inner_loop", ["aiftsmc", "px4_pid"])
def test_that_the_older_inner_loops_fall_outside_the_tolerances(fixture, inner_loop):
    rows = compare(fixture, inner_loop, airframes=("f450",),
                   segments=("roll_step_p10", "yaw_step_p90", "tilt_yaw_combo"))
    assert _fails(rows, "roll_step_p10", "rise_s")
    assert _fails(rows, "yaw_step_p90", "overshoot_pct")
    # the Euler-rate plant + per-axis control tilts in the body frame: the thrust direction
    # lags with the yaw (PX4 holds it in the world frame)
    assert _fails(rows, "tilt_yaw_combo", "az_err_rms_deg")


def test_that_a_mis_set_roll_gain_falls_outside_the_tolerances(fixture):
    rows = compare(fixture, "px4", px4_params={"MC_ROLL_P": 8.0}, airframes=("f450",),
                   segments=("roll_step_p10", "roll_sine_1Hz"))
    assert _fails(rows, "roll_step_p10", "rise_s")
    assert _fails(rows, "roll_sine_1Hz", "gain_db")


def test_that_without_yaw_weighting_the_tilt_direction_is_lost(fixture):
    rows = compare(fixture, "px4", px4_params={"MC_YAW_WEIGHT": 1.0}, airframes=("f450",),
                   segments=("tilt_yaw_combo",))
    assert _fails(rows, "tilt_yaw_combo", "az_err_rms_deg")


def test_that_param_set_of_mc_roll_p_changes_the_px4_response_over_mavlink():
    from sim_bridge.autopilot.px4_control import X_ATT_P

    from _sb_client import running_bridge

    def roll_step_peak_rate(c) -> float:
        """Peak roll rate [rad/s] over 0.8 s (sim) after a +10 deg roll setpoint."""
        half = math.radians(10.0) / 2
        t0 = c.sim_time_s()
        c.update_stream(q=(math.cos(half), math.sin(half), 0.0, 0.0), thrust=0.5)
        peak = 0.0
        while True:
            m = c.recv("ATTITUDE")
            if m.time_boot_ms / 1000 > t0 + 0.8:
                break
            peak = max(peak, m.rollspeed)
        c.update_stream(q=(1.0, 0.0, 0.0, 0.0), thrust=0.5)
        c.wait_sim_time(c.sim_time_s() + 1.5)
        return peak

    with running_bridge(speed=2.0, inner_loop="px4") as (bridge, (c,)):
        c.wait_ready()
        c.start_stream(50.0, thrust=0.6)
        c.collect(0.3)
        assert c.set_mode(6) == 0
        assert c.command_result(400, 1) == 0
        c.wait_sim_time(c.sim_time_s() + 2.0)
        c.update_stream(thrust=0.5)
        c.wait_sim_time(c.sim_time_s() + 1.0)
        p_default = roll_step_peak_rate(c)
        c.mav.param_set_send(1, 1, b"MC_ROLL_P", 8.0, 9)
        echo = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MC_ROLL_P")
        assert echo.param_value == 8.0
        c.wait_sim_time(c.sim_time_s() + 0.1)
        assert bridge.fleet.px4_params(0)[X_ATT_P] == 8.0
        p_fast = roll_step_peak_rate(c)
        c.stop_stream()
    # rate setpoint P * error: twice the gain, about twice the peak roll rate
    assert p_default > 0.3
    assert p_fast > 1.5 * p_default
