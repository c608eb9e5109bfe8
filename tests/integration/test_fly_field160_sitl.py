"""Tier 3 (MAVLink): `companion fly missions/field160.yaml --sitl` end to end, as a user runs it.

The real CLI runs as a subprocess: it starts sim_bridge as its own child process
(`python -m sim_bridge --mission ...`) on free UDP ports, flies the whole offboard lifecycle
through pymavlink, lands, stops the plant and writes its log and summary.  Each run is then
compared with the in-process run of the same mission.  Two plant modes:

* ``--lockstep``: the plant advances each 10 ms period only when every vehicle's setpoint for it
  arrived -- deterministic, and as fast as the machine allows;
* paced at ``--speed 2`` (wall-clock plant, the companion's clock follows the vehicles' time).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from companion.mission import load_mission
from companion.report import TickLog, compare_runs, mission_info_from_mission
from companion.sim.runner import run_sim

ROOT = Path(__file__).resolve().parents[2]
FIELD160 = ROOT / "missions" / "field160.yaml"


@pytest.fixture(scope="module")
def in_process():
    mission = load_mission(FIELD160)
    return mission, run_sim(mission)


def _fly(out: Path, *extra: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "fly", str(FIELD160), "--sitl", *extra,
         "--quiet", "--no-plots", "--out", str(out)],
        cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
        timeout=200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "sim_bridge (process)" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["flight_status"] == "COMPLETED"
    assert summary["sitl_mode"] == "process"
    failed = [c for c in summary["checks"] if not c["passed"]]
    assert not failed, failed
    m = summary["metrics"]
    assert m["coverage_fraction"] >= 0.99
    for vid in ("uav2", "uav3"):              # the leader is judged by its tracking error
        for ax, stats in m["formation"][vid].items():
            assert stats["rms_m"] < 0.10, (vid, ax, stats)
    tlogs = sorted(out.glob("mavlink-*.tlog"))
    assert tlogs and all(p.stat().st_size > 10000 for p in tlogs)
    assert "simulated" in (out / "sim_bridge.log").read_text()    # the plant exited cleanly
    return summary


def _agrees_with_in_process(out: Path, in_process) -> None:
    mission, sim = in_process
    fly_log = TickLog.from_csv(out / "log.csv")
    cmp = compare_runs(sim.log.to_arrays(), fly_log.to_arrays(),
                       mission_info_from_mission(mission), rel_tol=0.10)
    # Stated tolerance: trajectories within 10 % of the motion's RMS extent, and every
    # scalar metric within 10 % (relative to the larger value or its requirement limit).
    bad = [(i.name, round(i.rel_diff, 4)) for i in cmp.items if not i.passed]
    assert cmp.passed, bad


@pytest.mark.timeout(240)
def test_that_field160_flies_through_mavlink_in_lockstep_and_agrees_with_the_in_process_run(
        tmp_path, in_process):
    summary = _fly(tmp_path / "fly", "--lockstep")
    assert summary["lockstep"] is True
    assert summary["bridge_lockstep_timeouts"] == 0 and summary["lockstep_stalls"] == 0
    _agrees_with_in_process(tmp_path / "fly", in_process)


@pytest.mark.timeout(240)
def test_that_field160_flies_through_mavlink_at_speed_2_and_agrees_with_the_in_process_run(
        tmp_path, in_process):
    summary = _fly(tmp_path / "fly", "--speed", "2")
    assert summary["lockstep"] is False
    _agrees_with_in_process(tmp_path / "fly", in_process)
