"""`run_sim`'s compiled loop (`companion.sim.tick_loop`) flies the Python loop's floats.

Both loops run the same kernels in the same order; these runs compare them cell by cell
(NaN = NaN) on what each code path of the compiled loop touches: the EKF estimate and the
velocity blend (field160_half), the spray gate, a setpoint delay, no log, another inner loop
and the blend off (calm), take-off to disarm.  The full field160 flights are pinned against
runs recorded before the loop was compiled in tests/companion/test_sim_digest.py.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.mission import load_mission, mission_from_dict
from companion.sim import tick_loop
from companion.sim.runner import run_sim

ROOT = Path(__file__).resolve().parents[2]
HALF = ROOT / "missions" / "examples" / "field160_half.yaml"
CALM = ROOT / "missions" / "examples" / "calm.yaml"


def _same_run(mission, **kw):
    a = run_sim(mission, **kw)
    b = run_sim(mission, compiled=False, **kw)
    assert (a.sim_time_s, a.physics_steps, a.all_landed) == (b.sim_time_s, b.physics_steps,
                                                             b.all_landed)
    da, db = a.log.data, b.log.data
    assert da.shape == db.shape
    same = (da == db) | (np.isnan(da) & np.isnan(db))
    assert same.all(), f"{(~same).sum()} log cells differ, first at {np.argwhere(~same)[0]}"
    return a, b


@pytest.mark.timeout(600)
def test_that_the_compiled_loop_flies_the_python_loop_from_take_off_to_disarm():
    mission = load_mission(HALF)
    a, b = _same_run(mission)
    assert a.all_landed and len(a.log) > 0
    # the plant ends in the same state, and the log ends with every vehicle landed
    assert np.array_equal(a.log.data[-3:, :], b.log.data[-3:, :], equal_nan=True)


@pytest.mark.timeout(600)
def test_that_the_compiled_loop_matches_with_a_spray_gate_and_a_setpoint_delay():
    d = yaml.safe_load(HALF.read_text())
    d["spray"] = {"command": "do_set_actuator", "actuator": 1}
    mission = mission_from_dict(d)
    a, _ = _same_run(mission, setpoint_delay_s=0.03)
    spraying = a.log.to_arrays()["spraying"]
    assert 0 < np.sum(spraying > 0.5) < spraying.size      # the gate switched both ways


@pytest.mark.timeout(600)
def test_that_the_compiled_loop_matches_on_another_inner_loop_without_blend_or_log():
    mission = load_mission(CALM)
    assert mission.control.velocity_blend_omega_rad_s == 0.0
    assert mission.autopilot.inner_loop != "px4"
    short = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim,
                                                                 duration_limit_s=15.0))
    a = run_sim(short, record=False)
    b = run_sim(short, record=False, compiled=False)
    assert len(a.log) == len(b.log) == 0
    assert (a.sim_time_s, a.physics_steps) == (b.sim_time_s, b.physics_steps)
    _same_run(short)


@pytest.mark.timeout(600)
def test_that_the_compiled_loop_reports_where_its_time_went():
    run = run_sim(load_mission(CALM), record=True)
    parts = (run.control_wall_s, run.physics_wall_s, run.logging_wall_s)
    if tick_loop._HAVE_CYCLES:
        assert all(p > 0.0 for p in parts)
        assert sum(parts) <= run.wall_time_s
    else:
        assert parts == (0.0, 0.0, 0.0)


@pytest.mark.timeout(600)
def test_that_a_pilot_error_in_the_compiled_loop_raises_as_in_the_python_loop():
    """A NaN estimate makes eq. (4) undefined: both loops raise the same error at one tick."""
    mission = load_mission(CALM)
    errors = []
    for compiled in (True, False):
        run_args = dict(compiled=compiled)
        from companion.plant import fleet_for

        fleet = fleet_for(mission)
        fleet._states[1, 5] = np.nan          # uav2's vertical speed
        with pytest.raises(ValueError) as err:
            run_sim(mission, fleet=fleet, **run_args)
        errors.append(str(err.value))
    assert errors[0] == errors[1]


def test_that_an_empty_cache_reads_as_a_loop_still_to_compile(tmp_path):
    """`companion sim` prints its compile notice from this (companion.kernels.is_cached)."""
    import os
    import subprocess
    import sys

    code = ("from companion.kernels import is_cached\n"
            "from companion.sim.tick_loop import run_ticks\n"
            "print(is_cached(run_ticks))")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    assert out.strip() == "False"
