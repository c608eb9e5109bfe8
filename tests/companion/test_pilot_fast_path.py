"""The compiled paths of `companion sim` give the same floats as the object API of `companion fly`.

`FormationPilot.step_rows` (one numba call per tick: APF shaper + AIFTSMC agent of every
vehicle on preallocated arrays), `agent_law_kernel` and `TickRecorder.record_rows` are fast
paths of `FormationPilot.step`, `position_control` + eq. (4) and `TickRecorder.record`; these
tests require exact equality (the fast path reorders no floating-point operation).
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from companion.formation.agent import AgentState
from companion.formation.position import (
    LAW_N_OUT,
    OUT_E,
    OUT_EDOT,
    OUT_F,
    OUT_GAINS,
    OUT_MSG_ACC,
    OUT_PITCH,
    OUT_ROLL,
    OUT_S,
    OUT_SAT,
    OUT_THRUST,
    OUT_TRACK,
    TERM_COLS,
    PositionSmcMemory,
    PositionSmcParams,
    agent_law_kernel,
    consensus_error,
    position_control,
    thrust_attitude_from_accel,
)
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


@pytest.mark.parametrize("params", [
    PositionSmcParams(drag_n_s_m=(0.3, 0.3, 0.45)),
    PositionSmcParams.paper_literal(drag_n_s_m=(0.3, 0.3, 0.45)),
    PositionSmcParams(sig_mode="literal", sign_mode="tanh", adaptive_mode="paper",
                      anti_windup=False),
    PositionSmcParams(sign_mode="literal", max_tilt_rad=0.2),
    PositionSmcParams(adapt_dead_zone_m_s=1.5),
], ids=["default", "paper", "mixed", "tight-tilt", "dead-zone"])
def test_that_the_compiled_law_equals_the_pure_functions(params):
    rng = random.Random(11)
    kprm = params.kernel_array()
    for _ in range(500):
        pos = tuple(rng.uniform(-3, 3) for _ in range(3))
        vel = tuple(rng.uniform(-2, 2) for _ in range(3))
        off = [tuple(rng.uniform(-1, 1) for _ in range(3)) for _ in range(3)]
        n_terms = rng.randint(1, 3)
        terms = [(rng.uniform(0.2, 2.0),) + tuple(tuple(rng.uniform(-3, 3) for _ in range(3))
                                                   for _ in range(6)) for _ in range(n_terms)]
        mem = PositionSmcMemory(tuple(rng.uniform(-1, 1) for _ in range(3)),
                                tuple(rng.uniform(params.k1_init, params.k1_init + 3)
                                      for _ in range(3)),
                                tuple(rng.uniform(params.k2_init, params.k2_init + 2)
                                      for _ in range(3)))
        dt = rng.choice((0.0, 0.01, 0.004))
        yaw = rng.uniform(-math.pi, math.pi)
        r = tuple(rng.uniform(-3, 3) for _ in range(3))

        err = consensus_error(pos, vel, off[0], off[1], off[2], terms)
        f, mem2, diag = position_control(0.0, dt, err, mem, params)
        thrust, roll, pitch = thrust_attitude_from_accel(f, yaw, params.mass_kg,
                                                         params.gravity_m_s2)

        t_arr = np.array([[w, *p, *v, *a, *o, *ov, *oa] for w, p, v, a, o, ov, oa in terms])
        assert t_arr.shape[1] == TERM_COLS
        m_arr = np.array([*mem.integral, *mem.k1_hat, *mem.k2_hat])
        out = np.full(LAW_N_OUT, np.nan)
        code = agent_law_kernel(np.array(pos), np.array(vel), np.array([*off[0], *off[1], *off[2]]),
                                t_arr, n_terms, np.array(r), yaw, dt, m_arr, kprm, out)
        assert code == 0
        assert tuple(out[OUT_F:OUT_F + 3]) == f
        assert (out[OUT_THRUST], out[OUT_ROLL], out[OUT_PITCH]) == (thrust, roll, pitch)
        assert out[OUT_SAT] == float(diag.saturated)
        assert tuple(out[OUT_S:OUT_S + 3]) == diag.s
        assert tuple(out[OUT_E:OUT_E + 3]) == err.e_enu_m
        assert tuple(out[OUT_EDOT:OUT_EDOT + 3]) == err.e_dot_enu_m_s
        assert tuple(out[OUT_GAINS:OUT_GAINS + 6]) == tuple(
            g for k in range(3) for g in (mem.k1_hat[k], mem.k2_hat[k]))
        assert tuple(out[OUT_TRACK:OUT_TRACK + 3]) == tuple(p - q for p, q in zip(pos, r))
        dm = params._drag_over_m
        assert tuple(out[OUT_MSG_ACC:OUT_MSG_ACC + 3]) == tuple(
            f[k] - dm[k] * vel[k] for k in range(3))
        assert tuple(m_arr) == (*mem2.integral, *mem2.k1_hat, *mem2.k2_hat)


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
