"""The compiled paths of `companion sim` give the same floats as the object API of `companion fly`.

`FormationPilot.step_rows` (one numba call per tick: APF shaper + AIFTSMC agent of every
vehicle on preallocated arrays) and `TickRecorder.record_rows` are fast paths of
`FormationPilot.step` and `TickRecorder.record`; these tests require exact equality (the fast
path reorders no floating-point operation).  The position law itself exists once
(`companion.formation.position_law`); tests/companion/test_position_law.py pins it to
recorded outputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.formation.agent import AgentState
from companion.mission import load_mission
from companion.pilot import (
    ROW_ACC_CMD,
    ROW_CLEARANCE,
    ROW_DELTA_ACC,
    ROW_DELTA_POS,
    ROW_DELTA_VEL,
    ROW_EULER_D,
    ROW_FORM_ERR,
    ROW_FORM_ERR_RATE,
    ROW_GAINS,
    ROW_REF_ACC,
    ROW_REF_POS,
    ROW_REF_VEL,
    ROW_S,
    ROW_SATURATED,
    ROW_THRUST,
    ROW_TRACK_ERR,
    FormationPilot,
)
from companion.plant import fleet_for
from companion.recording import TickRecorder
from companion.sim.runner import _plant_internals

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"


def _states(rows, t, ids):
    return {v: AgentState(t, rows[i, 0:3].tolist(), rows[i, 3:6].tolist(),
                          rows[i, 6:9].tolist()) for i, v in enumerate(ids)}


def _object_row(o):
    """A PilotOutput in the step_rows layout."""
    c, ref = o.command, o.reference
    r = [(ROW_REF_POS, ref.pos_enu_m), (ROW_REF_VEL, ref.vel_enu_m_s),
         (ROW_REF_ACC, ref.acc_enu_m_s2), (ROW_DELTA_POS, ref.delta_pos_enu_m),
         (ROW_DELTA_VEL, ref.delta_vel_enu_m_s), (ROW_DELTA_ACC, ref.delta_acc_enu_m_s2),
         (ROW_ACC_CMD, c.acc_cmd_enu_m_s2), (ROW_EULER_D, c.euler_d_rad), (ROW_S, c.sliding_s),
         (ROW_GAINS, np.ravel(c.adaptive_gains)), (ROW_FORM_ERR, c.formation_error_enu_m),
         (ROW_FORM_ERR_RATE, c.formation_error_rate_enu_m_s),
         (ROW_TRACK_ERR, c.tracking_error_enu_m)]
    return r, (c.thrust_n, float(c.saturated), ref.clearance_m)


def _assert_same(out_obj, rows_fast, ids, where):
    for i, vid in enumerate(ids):
        groups, (thrust, sat, clear) = _object_row(out_obj[vid])
        for sl, val in groups:
            np.testing.assert_array_equal(rows_fast[i, sl], np.asarray(val, float),
                                          err_msg=f"{where} {vid} {sl}")
        assert rows_fast[i, ROW_THRUST] == thrust, (where, vid)
        assert rows_fast[i, ROW_SATURATED] == sat, (where, vid)
        assert rows_fast[i, ROW_CLEARANCE] == clear, (where, vid)


@pytest.fixture(scope="module")
def mission():
    return load_mission(FIELD160)


@pytest.mark.timeout(240)
def test_that_step_rows_equals_step_bit_for_bit_over_the_whole_field160_flight(mission):
    """Closed loop on the plant (obstacle passes, saturation, landing): both paths driven by
    the same states give identical outputs every tick, and hand identical state back."""
    a, b = FormationPilot(mission), FormationPilot(mission)
    fleet = fleet_for(mission)
    ids = a.vehicle_ids
    a.reset(0.0, _states(fleet.states, 0.0, ids))
    b.reset(0.0, _states(fleet.states, 0.0, ids))
    n_ticks = int(a.plan.end_s / 0.01)
    deflected = 0
    for k in range(n_ticks):
        t = k * 0.01
        rows = fleet.states
        out_a = a.step(t, _states(rows, t, ids))
        out_b = b.step_rows(t, rows)
        _assert_same(out_a, out_b, ids, f"tick {k}")
        deflected += bool(np.any(out_b[:, ROW_DELTA_POS] != 0.0))
        for i, vid in enumerate(ids):
            c = out_a[vid].command
            fleet.set_setpoint(i, c.thrust_n, c.euler_d_rad)
        fleet.step(10)
    assert deflected > 100          # the APF deflections were exercised
    b.sync()
    for vid in ids:
        assert a.agents[vid].memory == b.agents[vid].memory
        assert a.agents[vid].last_update_s == b.agents[vid].last_update_s
        assert a._messages[vid] == b._messages[vid]
        sa, sb = a._shaper_state[vid], b._shaper_state[vid]
        assert sa.t_s == sb.t_s
        np.testing.assert_array_equal(sa.delta_pos_enu_m, sb.delta_pos_enu_m)
        np.testing.assert_array_equal(sa.vortex_signs, sb.vortex_signs)


def test_that_alternating_the_two_paths_hands_the_state_over_exactly(mission):
    a, b = FormationPilot(mission), FormationPilot(mission)
    ids = a.vehicle_ids
    rng = np.random.default_rng(7)
    base = np.array([[*v.start_enu_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] for v in mission.vehicles])
    a.reset(0.0, _states(base, 0.0, ids))
    b.reset(0.0, _states(base, 0.0, ids))
    for k in range(60):
        t = 0.02 * k
        rows = base + rng.normal(0.0, 0.05, base.shape)
        out_a = a.step(t, _states(rows, t, ids))
        if (k // 7) % 2:
            out_b = b.step(t, _states(rows, t, ids))
            _assert_same(out_a, _rows_of(out_b, ids), ids, f"tick {k} (object)")
        else:
            _assert_same(out_a, b.step_rows(t, rows).copy(), ids, f"tick {k} (fast)")


def _rows_of(outs, ids):
    from companion.pilot import ROW_COLS
    r = np.full((len(ids), ROW_COLS), np.nan)
    for i, vid in enumerate(ids):
        groups, (thrust, sat, clear) = _object_row(outs[vid])
        for sl, val in groups:
            r[i, sl] = val
        r[i, ROW_THRUST], r[i, ROW_SATURATED], r[i, ROW_CLEARANCE] = thrust, sat, clear
    return r


def test_that_step_rows_refuses_time_going_backwards(mission):
    p = FormationPilot(mission)
    base = np.array([[*v.start_enu_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] for v in mission.vehicles])
    p.reset(0.0, _states(base, 0.0, p.vehicle_ids))
    p.step_rows(0.1, base)
    with pytest.raises(ValueError, match="backwards"):
        p.step_rows(0.05, base)


def test_that_record_rows_writes_the_same_log_as_record(mission):
    pilot = FormationPilot(mission)
    fleet = fleet_for(mission)
    ids = pilot.vehicle_ids
    obs = [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m, o.height_m)
           for o in mission.obstacles]
    full = 4.0 * mission.vehicle_model.max_thrust_per_motor_n
    ra = TickRecorder(ids, pilot.leader_id, obs, full)
    rb = TickRecorder(ids, pilot.leader_id, obs, full)
    pilot.reset(0.0, _states(fleet.states, 0.0, ids))
    plant = np.full((len(ids), 16), np.nan)
    for k in range(300):
        t = 0.01 * k
        rows = fleet.states
        outs = pilot.step(t, _states(rows, t, ids))
        _plant_internals(fleet, t, plant)
        with_plant = k % 2 == 0
        ra.record(t, "takeoff", k > 100, rows[:, 0:9], outs, plant if with_plant else None)
        rb.record_rows(t, "takeoff", k > 100, rows[:, 0:9], _rows_of(outs, ids),
                       plant if with_plant else None)
        for i, vid in enumerate(ids):
            c = outs[vid].command
            fleet.set_setpoint(i, c.thrust_n, c.euler_d_rad)
        fleet.step(10)
    np.testing.assert_array_equal(ra.log.data, rb.log.data)
    # nearest-vehicle distance: the brute-force definition
    d = ra.log.data
    pos = d[:, 3:6].reshape(-1, len(ids), 3)
    from companion.report.log import COL
    near = d[:, COL["nearest_vehicle_m"]].reshape(-1, len(ids))
    for i in range(len(ids)):
        others = [np.linalg.norm(pos[:, i] - pos[:, j], axis=1) for j in range(len(ids)) if j != i]
        np.testing.assert_allclose(near[:, i], np.min(others, axis=0), rtol=1e-14)
