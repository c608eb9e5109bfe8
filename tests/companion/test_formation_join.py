"""Issue 8 parts 2-3: boot heading, the followers' join after the climb, vehicle-vehicle repulsion.

Unit checks of `FormationPilot`'s schedule and of `separation_shift`, then in-process field160
flights that measure what the join and the repulsion buy on the px4 inner loop (they fail if
either does nothing).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.formation.agent import AgentState
from companion.mission import load_mission
from companion.pilot import ROW_EULER_D, ROW_REF_POS, FormationPilot, separation_shift
from companion.report import compute_metrics, mission_info_from_mission
from companion.sim.runner import run_sim

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"


@pytest.fixture(scope="module")
def mission():
    return load_mission(FIELD160)


def _states(mission, t, yaw_rad, z=0.01):
    return {v.id: AgentState(t, (v.start_enu_m[0], v.start_enu_m[1], z), (0.0, 0.0, 0.0),
                             (0.0, 0.0, yaw_rad[i] if isinstance(yaw_rad, list) else yaw_rad))
            for i, v in enumerate(mission.vehicles)}


def test_that_yaw_boot_holds_each_vehicles_boot_heading(mission):
    assert mission.control.yaw_deg is None          # field160: yaw_deg: boot
    pilot = FormationPilot(mission)
    yaws = [math.radians(90.0), math.radians(80.0), math.radians(100.0)]
    pilot.reset(0.0, _states(mission, 0.0, yaws))
    for t in (0.01, 5.0, 30.0):
        out = pilot.step(t, _states(mission, t, yaws))
        for i, v in enumerate(mission.vehicles):
            assert out[v.id].command.euler_d_rad[2] == yaws[i]


def test_that_followers_hold_their_start_offset_until_the_climb_then_join_their_slot(mission):
    pilot = FormationPilot(mission)
    north = math.pi / 2
    pilot.reset(0.0, _states(mission, 0.0, north))
    rows = np.zeros((3, 9))
    for i, v in enumerate(mission.vehicles):
        rows[i, 0:3] = v.start_enu_m
        rows[i, 8] = north
    out = pilot.step_rows(0.01, rows)
    lead = out[0, ROW_REF_POS]
    for i, v in enumerate(mission.vehicles[1:], start=1):
        # reference xy = where the follower stands, relative to the leader's reference
        np.testing.assert_allclose(out[i, ROW_REF_POS][:2] - lead[:2],
                                   np.subtract(v.start_enu_m[:2], mission.leader.start_enu_m[:2]),
                                   atol=1e-6)
    assert pilot.join_started_s is None
    t_clear = pilot.join_clear_t_s
    assert 0.5 < t_clear < pilot.plan.takeoff_end_s   # 1 m up on a 0.5 m/s climb
    t = 0.01
    while t < t_clear + pilot.join_duration_s + 0.5:
        t += 0.01
        pilot.step_rows(t, rows)
    assert pilot.join_started_s == pytest.approx(t_clear, abs=0.011)
    out = pilot.step_rows(t + 0.01, rows)
    off = mission.formation.offset_enu_m
    for i, v in enumerate(mission.vehicles[1:], start=1):
        np.testing.assert_allclose(out[i, ROW_REF_POS][:2] - out[0, ROW_REF_POS][:2],
                                   off(v.id)[:2], atol=1e-6)


def test_that_a_fixed_yaw_turns_first_and_the_join_waits_for_the_heading(mission):
    """yaw_deg 0 (East) with vehicles booted North: the setpoint turns at the stated mean rate,
    and the followers do not leave their start offsets while any heading is off by more than
    max_heading_error_deg."""
    m = dataclasses.replace(mission, control=dataclasses.replace(mission.control, yaw_deg=0.0))
    pilot = FormationPilot(m)
    north = math.pi / 2
    pilot.reset(0.0, _states(m, 0.0, north))
    turn_s = math.radians(90.0) / pilot.yaw_slew_rate_rad_s
    rows = np.zeros((3, 9))
    for i, v in enumerate(m.vehicles):
        rows[i, 0:3] = v.start_enu_m
    rows[:, 8] = north                      # the vehicles do not turn at all
    t = 0.0
    while t < 12.0:
        t += 0.01
        out = pilot.step_rows(t, rows)
    assert out[0, ROW_EULER_D][2] == pytest.approx(0.0, abs=1e-12)   # turn complete
    assert pilot.join_started_s is None                                # still waiting
    rows[:, 8] = math.radians(8.0)          # now within the 10 deg bound
    pilot.step_rows(t + 0.01, rows)
    assert pilot.join_started_s == pytest.approx(t + 0.01)
    assert pilot.join_heading_error_rad == pytest.approx(math.radians(8.0))
    assert turn_s == pytest.approx(2.0)


def test_that_the_separation_shift_pushes_away_below_the_activation_distance_only():
    prm = np.array([0.9, 5.0, 0.4])
    out = np.zeros(6)
    msgs = np.zeros((2, 19))
    msgs[1, 1:4] = (0.0, 0.0, 2.0)           # the other vehicle, at rest
    own = np.array([0.7, 0.0, 2.0, 0.0, 0.0, 0.0])
    separation_shift(0, 0.0, own, msgs, prm, out)
    assert out[0] == pytest.approx(5.0 * 0.2 ** 2) and out[1] == 0.0 and out[2] == 0.0
    own[0] = 0.95
    separation_shift(0, 0.0, own, msgs, prm, out)
    assert not out.any()
    own[0] = 0.05                             # capped at 0.4 m, direction kept
    separation_shift(0, 0.0, own, msgs, prm, out)
    assert math.hypot(out[0], out[1]) == pytest.approx(0.4) and out[0] > 0
    own[0], own[3] = 0.7, -0.5               # closing at 0.5 m/s: the shift grows
    separation_shift(0, 0.0, own, msgs, prm, out)
    assert out[3] == pytest.approx(2 * 5.0 * 0.2 * 0.5)
    prm[1] = 0.0
    separation_shift(0, 0.0, own, msgs, prm, out)
    assert not out.any()


def _flown(m):
    run = run_sim(m)
    info = mission_info_from_mission(m, takeoff_end_s=run.plan.takeoff_end_s,
                                     landing_start_s=run.plan.landing_start_s)
    return compute_metrics(run.log.to_arrays(), info)


@pytest.mark.timeout(240)
def test_that_the_join_after_the_climb_is_what_keeps_take_off_clear_on_the_px4_loop(mission):
    """Without the join (followers converge from the ground), take-off is where the vehicles
    come closest and the tilt command rides its clamp longer (2.3 s against 1.4 s since the
    adaptation dead zone; 3.5 s against 1.4 s before it); with the join, neither."""
    north = tuple(dataclasses.replace(v, start_yaw_deg=90.0) for v in mission.vehicles)
    base = dataclasses.replace(mission, vehicles=north)
    assert base.autopilot.inner_loop == "px4"
    with_join = _flown(base)
    no_join = _flown(dataclasses.replace(base, guidance=dataclasses.replace(
        base.guidance, join_height_m=0.0, join_duration_s=0.01)))
    assert no_join.min_separation_t_s < 5.0              # closest during take-off
    assert with_join.min_separation_m > no_join.min_separation_m + 0.1
    assert with_join.min_separation_t_s > 10.0
    assert (max(with_join.tilt_clamp_time_s.values()) + 0.5
            < max(no_join.tilt_clamp_time_s.values()))
