"""Tier 3 (in-process): the paper's field160 mission meets issue 8's numbers, computed from the log,
with either inner loop (px4, the default; the paper's aiftsmc), with the vehicles booting
facing North (as PX4 SIH) instead of the mission's East, and with PX4-EKF-like estimate
errors (`autopilot.estimator: ekf`, seed 0: the controller sees the estimate, as on PX4).

The metrics come from `companion.report` reading the per-tick log; the runner does not judge
itself.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.mission import load_mission
from companion.report import (
    check_requirements,
    compare_runs,
    compute_metrics,
    mission_info_from_mission,
)
from companion.sim.runner import run_sim

ROOT = Path(__file__).resolve().parents[2]
FIELD160 = ROOT / "missions" / "field160.yaml"


def _variant(inner_loop: str, boot_yaw_deg: float | None, estimator: str = "ideal"):
    mission = load_mission(FIELD160)
    mission = dataclasses.replace(mission, autopilot=dataclasses.replace(
        mission.autopilot, inner_loop=inner_loop, estimator=estimator))
    if boot_yaw_deg is not None:
        mission = dataclasses.replace(mission, vehicles=tuple(
            dataclasses.replace(v, start_yaw_deg=boot_yaw_deg) for v in mission.vehicles))
    return mission


@pytest.fixture(scope="module", params=[("px4", None), ("aiftsmc", None), ("px4", 90.0),
                                        ("px4", 90.0, "ekf")],
                ids=["px4", "aiftsmc", "px4-north-boot", "px4-north-boot-ekf-estimate"])
def field160(request):
    mission = _variant(*request.param)
    run = run_sim(mission)
    info = mission_info_from_mission(mission, takeoff_end_s=run.plan.takeoff_end_s,
                                     landing_start_s=run.plan.landing_start_s)
    arrays = run.log.to_arrays()
    return mission, run, info, arrays, compute_metrics(arrays, info)


@pytest.mark.timeout(240)
def test_that_field160_meets_every_requirement_of_the_issue(field160):
    _, run, _, _, metrics = field160
    checks = check_requirements(metrics)
    failed = [f"{c.name}={c.value} (limit {c.limit})" for c in checks if not c.passed]
    assert not failed, failed
    assert run.all_landed
    # the numbers the issue states, read back explicitly
    assert metrics.coverage_fraction >= 0.99
    assert min(metrics.min_obstacle_clearance_m.values()) >= 0.3
    assert metrics.min_separation_m >= 0.7
    assert metrics.leader_tracking_rms_m < 0.15
    assert set(metrics.follower_ids) == {"uav2", "uav3"}
    for vid in metrics.follower_ids:          # the leader is judged by its tracking error
        for ax, stats in metrics.formation[vid].items():
            assert stats.rms_m < 0.10, (vid, ax, stats)
    # the tilt check judges the flown attitude; the command clamp is reported next to it
    assert metrics.tilt_clamp_rad == pytest.approx(math.radians(14.0))
    for vid, flown in metrics.max_tilt_rad.items():
        assert flown <= math.radians(15.0), vid
        assert metrics.max_tilt_cmd_rad[vid] <= metrics.tilt_clamp_rad + 1e-9, vid


@pytest.mark.timeout(240)
def test_that_the_log_has_no_nan_and_the_formation_really_flew_the_field(field160):
    mission, run, info, arrays, _ = field160
    # the estimate the log holds is off the truth by 0.37 m (std, vertical) with ekf
    ekf = mission.autopilot.estimator_kind() == "ekf"
    z_tol, ground_tol = (0.3, 0.4) if ekf else (0.15, 0.05)
    for name, col in arrays.items():
        if col.dtype.kind == "f" and not name.startswith("form_err"):
            assert np.all(np.isfinite(col)), name
    for vid in info.vehicle_ids:
        rows = arrays["vehicle"] == vid
        x, y = arrays["pos_enu_x_m"][rows], arrays["pos_enu_y_m"][rows]
        assert x.max() - x.min() > 15.0 and y.max() - y.min() > 6.0
        assert arrays["pos_enu_z_m"][rows].max() == pytest.approx(2.0, abs=z_tol)
        assert arrays["pos_enu_z_m"][rows][-1] < ground_tol  # back on the ground (estimate)
    assert run.all_landed                                     # the plant's truth


@pytest.mark.timeout(300)
def test_that_250_hz_and_1_khz_control_agree_within_5_percent():
    mission = load_mission(FIELD160)
    a = run_sim(mission, control_rate_hz=250.0)
    b = run_sim(mission, control_rate_hz=1000.0)
    cmp = compare_runs(a.log.to_arrays(), b.log.to_arrays(), mission_info_from_mission(mission),
                       rel_tol=0.05)
    bad = [(i.name, i.rel_diff) for i in cmp.items if not i.passed]
    assert cmp.passed, bad
    assert not math.isnan(cmp.items[0].rel_diff)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("estimator", ["ideal", "ekf"])
def test_that_field160_on_sihs_default_airframe_meets_every_requirement(estimator):
    """missions/examples/field160_sih_default.yaml: field160 with PX4 SIH's default airframe
    (1.0 kg, 5 N motors, 4x the F450's drag), as flown on unmodified PX4 SIH by tests_px4."""
    mission = load_mission(ROOT / "missions" / "examples" / "field160_sih_default.yaml")
    assert mission.vehicle_model.mass_kg == 1.0
    mission = dataclasses.replace(mission, autopilot=dataclasses.replace(
        mission.autopilot, estimator=estimator))
    run = run_sim(mission)
    info = mission_info_from_mission(mission, takeoff_end_s=run.plan.takeoff_end_s,
                                     landing_start_s=run.plan.landing_start_s)
    checks = check_requirements(compute_metrics(run.log.to_arrays(), info))
    failed = [f"{c.name}={c.value} (limit {c.limit})" for c in checks if not c.passed]
    assert not failed, failed
    assert run.all_landed
