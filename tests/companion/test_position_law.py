"""The one position law (companion.formation.position_law) against outputs recorded before its
pure-Python twin was removed.

The law used to exist twice (pure functions for `companion fly`, a numba copy for `companion
sim`) and a test compared the two.  Now the compiled kernel, its pure-Python original
(``py_func``, what the object API runs) and the object API itself must each reproduce, bit
for bit, the outputs recorded at main ee12444 (``data/position_law_recorded.json``) over the
same 500 random inputs per parameter set that the old comparison used.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
from pathlib import Path

import numpy as np
import pytest

from companion.formation.agent import AgentState, FormationAgent, NeighbourMessage
from companion.formation.position import (
    PositionSmcMemory,
    PositionSmcParams,
    consensus_error,
    position_control,
    thrust_attitude_from_accel,
)
from companion.formation.position_law import (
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
    agent_law_kernel,
)

RECORDED = json.loads((Path(__file__).parent / "data" / "position_law_recorded.json")
                      .read_text())
# the recorded row: the kernel's output row as it was then (29 values), then the memory (9)
_OLD_N_OUT = 29

PARAMS = {
    "default": PositionSmcParams(drag_n_s_m=(0.3, 0.3, 0.45)),
    "paper": PositionSmcParams.paper_literal(drag_n_s_m=(0.3, 0.3, 0.45)),
    "mixed": PositionSmcParams(sig_mode="literal", sign_mode="tanh", adaptive_mode="paper",
                               anti_windup=False),
    "tight-tilt": PositionSmcParams(sign_mode="literal", max_tilt_rad=0.2),
    "dead-zone": PositionSmcParams(adapt_dead_zone_m_s=1.5),
}


def _cases(params, n=500):
    """The inputs of the old twin comparison (same generator, same order)."""
    rng = random.Random(11)
    for _ in range(n):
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
        yield pos, vel, off, terms, mem, dt, yaw, r


def _rows(run, params):
    """(hex digest over every case, hex rows of the first 3 cases), run(case) -> (out, mem)."""
    h = hashlib.sha256()
    first = []
    for i, case in enumerate(_cases(params)):
        out, mem = run(case)
        vals = [float(x).hex() for x in (*out[:_OLD_N_OUT], *mem)]
        h.update(",".join(vals).encode())
        if i < 3:
            first.append(vals)
    return h.hexdigest(), first


def _compiled(params):
    prm = params.kernel_array()

    def run(case):
        pos, vel, off, terms, mem, dt, yaw, r = case
        t_arr = np.array([[w, *a, *b, *c, *d, *e, *f] for w, a, b, c, d, e, f in terms])
        m = np.array([*mem.integral, *mem.k1_hat, *mem.k2_hat])
        out = np.full(LAW_N_OUT, np.nan)
        assert agent_law_kernel(np.array(pos), np.array(vel),
                                np.array([*off[0], *off[1], *off[2]]), t_arr, len(terms),
                                np.array(r), yaw, dt, m, prm, out) == 0
        return out, m
    return run


def _pure(params):
    """The kernel's pure-Python original on lists of Python floats (the object API's way)."""
    def run(case):
        pos, vel, off, terms, mem, dt, yaw, r = case
        rows = tuple((w, *a, *b, *c, *d, *e, *f) for w, a, b, c, d, e, f in terms)
        m = [*mem.integral, *mem.k1_hat, *mem.k2_hat]
        out = [math.nan] * LAW_N_OUT
        assert agent_law_kernel.py_func(pos, vel, (*off[0], *off[1], *off[2]), rows,
                                        len(rows), r, yaw, dt, m,
                                        params._kernel_row, out) == 0
        return out, m
    return run


def _object_api(params):
    """consensus_error -> position_control -> eq. (4), laid out like the kernel row."""
    def run(case):
        pos, vel, off, terms, mem, dt, yaw, r = case
        err = consensus_error(pos, vel, off[0], off[1], off[2], terms)
        f, mem2, diag = position_control(0.0, dt, err, mem, params)
        thrust, roll, pitch = thrust_attitude_from_accel(f, yaw, params.mass_kg,
                                                         params.gravity_m_s2)
        out = [math.nan] * LAW_N_OUT
        out[OUT_F:OUT_F + 3] = f
        out[OUT_THRUST], out[OUT_ROLL], out[OUT_PITCH] = thrust, roll, pitch
        out[OUT_PITCH + 1] = yaw
        out[OUT_SAT] = float(diag.saturated)
        out[OUT_S:OUT_S + 3] = diag.s
        out[OUT_GAINS:OUT_GAINS + 6] = [g for k in range(3)
                                        for g in (mem.k1_hat[k], mem.k2_hat[k])]
        out[OUT_E:OUT_E + 3] = err.e_enu_m
        out[OUT_EDOT:OUT_EDOT + 3] = err.e_dot_enu_m_s
        out[OUT_TRACK:OUT_TRACK + 3] = [p - q for p, q in zip(pos, r)]
        dm = params._drag_over_m
        out[OUT_MSG_ACC:OUT_MSG_ACC + 3] = [f[k] - dm[k] * vel[k] for k in range(3)]
        return out, [*mem2.integral, *mem2.k1_hat, *mem2.k2_hat]
    return run


@pytest.mark.parametrize("name", list(PARAMS))
@pytest.mark.parametrize("path", [_compiled, _pure, _object_api],
                         ids=["compiled", "py_func", "object-api"])
def test_that_the_law_reproduces_the_recorded_outputs_bit_for_bit(name, path):
    params = PARAMS[name]
    digest, first = _rows(path(params), params)
    assert first == RECORDED[name]["first_cases"]
    assert digest == RECORDED[name]["sha256"]


def test_that_the_recording_is_not_trivial():
    """The recorded rows hold real commands: thrust within its limits, nonzero errors."""
    for rec in RECORDED.values():
        if not isinstance(rec, dict):
            continue
        for row in rec["first_cases"]:
            vals = [float.fromhex(v) for v in row]
            assert 0.0 < vals[OUT_THRUST] < 30.0
            assert any(abs(v) > 1e-3 for v in vals[OUT_E:OUT_E + 3])


def test_that_a_follower_agent_gives_the_kernel_row_of_its_inputs():
    """FormationAgent.update (the `companion fly` path) is the kernel on its message terms."""
    params = PARAMS["default"]
    agent = FormationAgent("f1", {"lead": 1.0}, is_leader=False,
                           nominal_offset_enu_m=(0.0, -4.0, 0.0), params=params)
    ref = ((1.0, -4.0, 5.0), (0.5, 0.0, 0.0), (0.0, 0.0, 0.0), (0.1, 0.0, 0.0),
           (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.2)
    state = AgentState(0.5, (1.2, -3.7, 4.8), (0.4, 0.1, -0.05), (0.0, 0.0, 0.1))
    msg = NeighbourMessage("lead", 0.5, (0.9, 0.1, 5.1), (0.5, 0.0, 0.0), (0.0, 0.1, 0.0),
                           (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    agent.update(0.49, state, ref, {"lead": msg})
    cmd, out_msg = agent.update(0.5, state, ref, {"lead": msg})

    out = np.full(LAW_N_OUT, np.nan)
    mem = np.array([0.0, 0.0, 0.0, *(params.k1_init,) * 3, *(params.k2_init,) * 3])
    first = np.full(LAW_N_OUT, np.nan)
    terms = np.array([[1.0, 0.9, 0.1, 5.1, 0.5, 0.0, 0.0, 0.0, 0.1, 0.0, *(0.0,) * 9]])
    own_off = np.array([0.1, -4.0, 0.0, *(0.0,) * 6])
    for t, dt, o in ((0.49, 0.0, first), (0.5, 0.01, out)):
        assert agent_law_kernel(np.array(state.pos_enu_m), np.array(state.vel_enu_m_s),
                                own_off, terms, 1, np.array(ref[0]), 0.2, dt if t == 0.49
                                else 0.5 - 0.49, mem, params.kernel_array(), o) == 0
    assert cmd.thrust_n == out[OUT_THRUST]
    assert cmd.euler_d_rad == (out[OUT_ROLL], out[OUT_PITCH], 0.2)
    assert cmd.acc_cmd_enu_m_s2 == tuple(out[OUT_F:OUT_F + 3])
    assert cmd.formation_error_enu_m == tuple(out[OUT_E:OUT_E + 3])
    assert out_msg.acc_enu_m_s2 == tuple(out[OUT_MSG_ACC:OUT_MSG_ACC + 3])
    assert agent.memory == PositionSmcMemory(tuple(mem[0:3]), tuple(mem[3:6]), tuple(mem[6:9]))
