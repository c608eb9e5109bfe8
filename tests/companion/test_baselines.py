"""control.law baselines: their definitions, the loader key, and each flying field160."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from companion.errors import MissionError
from companion.formation.baselines import CascadedPidGains, law_params_kwargs, pid_as_sliding
from companion.formation.position import PositionSmcParams
from companion.formation.position_law import LAW_N_OUT, OUT_F, agent_law_kernel
from companion.mission.load import load_mission, mission_from_dict
from companion.report import check_requirements, compute_metrics, mission_info_from_mission
from companion.sim.runner import run_sim


def test_pid_factorisation_reproduces_the_cascade_polynomial():
    g = CascadedPidGains(pos_p_1_s=1.0, vel_p_1_s=3.0, vel_i_1_s2=1.0)
    k1, c2, c3 = pid_as_sliding(g)
    # (s + k1)(s^2 + c2 s + c3) == s^3 + Kv s^2 + (Kv Kp + Ki) s + Ki Kp
    poly = np.polymul([1.0, k1], [1.0, c2, c3])
    assert poly == pytest.approx([1.0, 3.0, 4.0, 1.0], abs=1e-12)


def _law_accel(law: str, e: float, ed: float, integral: float) -> float:
    """x acceleration of the compiled law for a leader with error e, rate ed, integral I."""
    base = load_mission("missions/field160.yaml").position_smc_kwargs()
    prm = PositionSmcParams(**law_params_kwargs(law, base))
    mem = np.array([integral, 0, 0, prm.k1_init, prm.k1_init, prm.k1_init,
                    prm.k2_init, prm.k2_init, prm.k2_init], dtype=float)
    terms = np.zeros((1, 19))
    terms[0, 0] = 1.0                       # leader: one term, the reference (0, 0, 5)
    terms[0, 3] = 5.0
    out = np.zeros(LAW_N_OUT)
    assert agent_law_kernel(np.array([e, 0, 5.0]), np.array([ed, 0, 0]), np.zeros(9), terms, 1,
                            np.array([0, 0, 5.0]), 0.0, 0.0, mem, prm.kernel_array(), out) == 0
    return float(out[OUT_F]), prm


def test_pid_law_is_the_cascaded_pid_on_the_position_error():
    # a = k/m v - Kd e' - Kp' e - Ki' I with Kd = 3, Kp' = 4, Ki' = 1 (plus the model's drag
    # compensation k/m v, as every law here has)
    for e, ed, integ in ((0.3, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, 0.0, 0.5), (0.1, -0.1, 0.2)):
        a, prm = _law_accel("pid", e, ed, integ)
        drag = prm._drag_over_m[0] * ed
        assert a == pytest.approx(drag - 3.0 * ed - 4.0 * e - 1.0 * integ, abs=1e-9)


def test_linear_smc_is_the_aiftsmc_surface_with_linear_terms_and_fixed_gains():
    e, ed, integ = 0.2, 0.1, 0.05
    a, prm = _law_accel("linear_smc", e, ed, integ)
    assert (prm.alpha, prm.lam, prm.rho1, prm.rho2) == (1.0, 0.0, 0.0, 0.0)
    s = prm.c1 * ed + prm.c2 * e + prm.c3 * integ
    want = (prm._drag_over_m[0] * ed
            - (prm.c2 * ed + prm.c3 * e + prm.k1_init * s
               + prm.k2_init * math.tanh(s / prm.sign_eps_m_s)) / prm.c1)
    assert a == pytest.approx(want, abs=1e-12)
    # and it differs from the AIFTSMC for the same error (fractional powers)
    assert _law_accel("aiftsmc", e, ed, integ)[0] != pytest.approx(a, abs=1e-6)


def test_unknown_law_is_rejected_with_its_key_path():
    raw = yaml.safe_load(open("missions/field160.yaml"))
    raw["control"]["law"] = "lqr"
    with pytest.raises(MissionError) as err:
        mission_from_dict(raw)
    assert "control.law" in str(err.value) and "px4_position" in str(err.value)


def _fly(law: str):
    m0 = load_mission("missions/field160.yaml")
    m = dataclasses.replace(m0, control=dataclasses.replace(m0.control, law=law))
    run = run_sim(m)
    info = mission_info_from_mission(m, takeoff_end_s=run.plan.takeoff_end_s,
                                     landing_start_s=run.plan.landing_start_s)
    metrics = compute_metrics(run.log.to_arrays(), info)
    return run, {c.name for c in check_requirements(metrics) if not c.passed}


# What each baseline passes on field160 in-process (ideal estimate), measured: the linear SMC
# and the cascaded PID pass all 18 checks; PX4's position control misses leader tracking
# (0.27 m RMS > 0.15 m: its P-PID loop lags the moving reference) and so coverage.
@pytest.mark.parametrize("law, failing", [
    ("linear_smc", set()),
    ("pid", set()),
    ("px4_position", {"leader_tracking_rms", "coverage"}),
])
def test_each_baseline_flies_field160_to_the_end(law, failing):
    run, failed = _fly(law)
    assert failed == failing            # includes mission_completed: every vehicle landed
