"""Tier 3 (MAVLink): `companion fly missions/field160.yaml --sitl` end to end, as a user runs it.

The real CLI runs as a subprocess: it starts sim_bridge as its own child process
(`python -m sim_bridge --config ...`) on free UDP ports, flies the whole offboard lifecycle
through pymavlink, lands, stops the plant and writes its log and summary.  Each run is then
compared with the in-process run of the same mission (with the plant's boot heading: --sitl
boots every vehicle facing North, as PX4 SIH does, the mission says East).  The default inner
loop is px4; one lockstep run flies the paper's aiftsmc (``--inner-loop aiftsmc``, same file).
Two plant modes:

* ``--lockstep``: the plant advances each 10 ms period only when every vehicle's setpoint for it
  arrived -- deterministic, and as fast as the machine allows;
* paced at speed 1 (wall-clock plant, the companion's clock follows the vehicles' time).
"""

from __future__ import annotations

import dataclasses
import json
import math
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


def _north(mission, inner_loop):
    return dataclasses.replace(
        mission, vehicles=tuple(dataclasses.replace(v, start_yaw_deg=90.0)
                                for v in mission.vehicles),
        autopilot=dataclasses.replace(mission.autopilot, inner_loop=inner_loop))


@pytest.fixture(scope="module")
def in_process():
    mission = _north(load_mission(FIELD160), "px4")
    return mission, run_sim(mission)


@pytest.fixture(scope="module")
def in_process_aiftsmc():
    mission = _north(load_mission(FIELD160), "aiftsmc")
    return mission, run_sim(mission)


def _boot_heading_held(out: Path) -> None:
    """Every vehicle booted facing North and the controller kept that heading (yaw_deg: boot):
    no 90 deg turn to East, the failure seen on real PX4 SIH."""
    log = TickLog.from_csv(out / "log.csv").to_arrays()
    for vid in ("uav1", "uav2", "uav3"):
        rows = log["vehicle"] == vid
        yaw0 = log["yaw_rad"][rows][0]
        assert abs(yaw0 - math.pi / 2) < math.radians(2.0), (vid, math.degrees(yaw0))
        assert abs(log["yaw_cmd_rad"][rows][0] - yaw0) < math.radians(1.0), vid


def _fly(out: Path, *extra: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "fly", str(FIELD160), "--sitl", *extra,
         "--quiet", "--no-plots", "--out", str(out)],
        cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
        timeout=400)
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


# On the px4 loop the MAVLink path (50 Hz telemetry, transport) adds delay to PX4's own lag:
# the obstacle clearance (0.46 vs 0.61 m in-process) and the worst formation RMS (0.036 vs
# 0.024 m) differ by more than 10 %, both still inside their limits; the rest agrees.
PX4_NOT_COMPARED = ("min_obstacle_clearance_m", "worst_formation_rms_m")
PACED_NOT_COMPARED = ("min_separation_m", "leader_tracking_rms_m")


def _agrees_with_in_process(out: Path, in_process, skip: tuple[str, ...] = ()) -> None:
    mission, sim = in_process
    fly_log = TickLog.from_csv(out / "log.csv")
    cmp = compare_runs(sim.log.to_arrays(), fly_log.to_arrays(),
                       mission_info_from_mission(mission), rel_tol=0.10)
    # Stated tolerance: trajectories within 10 % of the motion's RMS extent, and every
    # scalar metric (but ``skip``) within 10 % (relative to the larger value or its limit).
    bad = [(i.name, round(i.rel_diff, 4)) for i in cmp.items
           if not i.passed and i.name not in skip]
    assert not bad, bad
    assert sum(i.name.startswith("trajectory[") for i in cmp.items) == 3


@pytest.mark.timeout(240)
def test_that_field160_flies_through_mavlink_in_lockstep_and_agrees_with_the_in_process_run(
        tmp_path, in_process):
    summary = _fly(tmp_path / "fly", "--lockstep")
    assert summary["lockstep"] is True
    assert summary["inner_loop"] == "px4" and summary["boot_heading"] == "north"
    assert summary["bridge_lockstep_timeouts"] == 0 and summary["lockstep_stalls"] == 0
    _boot_heading_held(tmp_path / "fly")
    _agrees_with_in_process(tmp_path / "fly", in_process, PX4_NOT_COMPARED)


@pytest.mark.timeout(240)
def test_that_field160_flies_through_mavlink_with_px4_ekf_like_estimate_errors(tmp_path):
    """The plant reports (and PX4's attitude loop controls on) an estimate with the drift and
    noise measured on PX4 SIH (`--estimator ekf`); the companion only ever sees that, as on
    real PX4, and the same file passes every check (deterministic: lockstep, seeded errors)."""
    summary = _fly(tmp_path / "fly", "--lockstep", "--estimator", "ekf")
    assert summary["inner_loop"] == "px4" and summary["lockstep"] is True
    assert summary["plant_estimator"] == "ekf"
    assert "inner loop px4, estimate ekf" in (tmp_path / "fly" / "sim_bridge.log").read_text()
    _boot_heading_held(tmp_path / "fly")


@pytest.mark.timeout(240)
def test_that_the_same_file_flies_the_papers_aiftsmc_loop_in_lockstep(tmp_path,
                                                                       in_process_aiftsmc):
    summary = _fly(tmp_path / "fly", "--lockstep", "--inner-loop", "aiftsmc")
    assert summary["inner_loop"] == "aiftsmc"
    _boot_heading_held(tmp_path / "fly")
    _agrees_with_in_process(tmp_path / "fly", in_process_aiftsmc)


@pytest.mark.timeout(480)
def test_that_field160_flies_through_mavlink_paced_and_agrees_with_the_in_process_run(
        tmp_path, in_process):
    # Paced at the README's speed 1.  At --speed 2 the px4 loop through MAVLink is marginal:
    # one idle-machine run had uav3's y formation RMS at 0.112 m against the 0.10 m limit
    # (others passed), the doubled transport delay in vehicle time against PX4's lag.
    summary = _fly(tmp_path / "fly")
    assert summary["lockstep"] is False
    _boot_heading_held(tmp_path / "fly")
    # A paced plant's timing is the machine's (telemetry jitter, a lag dropped under load, a
    # mission-time hold): its closest approach and leader tracking differ from the in-process
    # run by 10 % on an idle machine and 20-30 % on a loaded one (measured), always inside
    # their limits, which _fly checks.  The lockstep runs compare those metrics exactly.
    _agrees_with_in_process(tmp_path / "fly", in_process,
                            PX4_NOT_COMPARED + PACED_NOT_COMPARED)
