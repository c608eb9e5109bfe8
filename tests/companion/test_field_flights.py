"""Tier 3 (in-process): the issue's test fields fly in `companion sim` with per-vehicle spraying:
coverage >= 99 % of the sprayable area (field minus holes and tree footprints) counted from the
sprayed samples only, no sample sprayed outside the field or over a hole, no vehicle in a hole,
every other requirement of the report.  And the GeoJSON example (hofacker)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon
from test_field_coverage import COLLINEAR, HOLE_FIELD, L_FIELD, POND, U_FIELD

from companion.mission import load_mission, mission_from_dict
from companion.report import check_requirements, compute_metrics, mission_info_from_mission
from companion.sim.runner import run_sim

ROOT = Path(__file__).resolve().parents[2]

BASE = {
    "schema_version": 1, "name": "test_field",
    "field": {"working_height_m": 2.0, "swath_width_m": 1.6, "lane_overlap_m": 0.3},
    "vehicles": [
        {"id": "uav1", "role": "leader", "start_enu_m": [2.0, 3.0, 0.0]},
        {"id": "uav2", "role": "follower", "start_enu_m": [1.0, 2.0, 0.0]},
        {"id": "uav3", "role": "follower", "start_enu_m": [1.0, 4.0, 0.0]}],
    "formation": {"offsets_enu_m": {"uav1": [0, 0, 0], "uav2": [0, -1, 0], "uav3": [0, 1, 0]},
                  "receive_from": {"uav2": {"uav1": 1.0}, "uav3": {"uav2": 1.0}}},
    "guidance": {"cruise_speed_m_s": 1.5},
    "control": {"max_tilt_deg": 14.0},
    "spray": {"command": "do_set_actuator", "actuator": 1},
    "sim": {"duration_limit_s": 900.0},
}

FIELDS = {
    # field160's 16 m x 10 m rectangle, spray-gated here (field160.yaml itself has no boom)
    "rectangle": dict(boundary_enu_m=[(0, 0), (16, 0), (16, 10), (0, 10)]),
    "L": dict(boundary_enu_m=L_FIELD),
    "U_across_the_lanes": dict(boundary_enu_m=U_FIELD, heading=0.0),
    "hole": dict(boundary_enu_m=HOLE_FIELD, holes_enu_m=[POND],
                 obstacles=[{"id": "tree1", "center_enu_m": [6.0, 16.2], "radius_m": 0.3,
                             "height_m": 5.0, "influence_distance_m": 1.5}]),
    "collinear": dict(boundary_enu_m=COLLINEAR),
}


def _mission(name: str):
    spec = copy.deepcopy(FIELDS[name])
    d = copy.deepcopy(BASE)
    d["name"] = name
    d["field"]["boundary_enu_m"] = spec.pop("boundary_enu_m")
    if "holes_enu_m" in spec:
        d["field"]["holes_enu_m"] = spec.pop("holes_enu_m")
    if "heading" in spec:
        d["guidance"]["lane_heading_deg"] = spec.pop("heading")
    d["obstacles"] = spec.pop("obstacles", [])
    return mission_from_dict(d)


def _fly(mission):
    run = run_sim(mission)
    info = mission_info_from_mission(mission, takeoff_end_s=run.plan.takeoff_end_s,
                                     landing_start_s=run.plan.landing_start_s)
    arrays = run.log.to_arrays()
    metrics = compute_metrics(arrays, info)
    checks = check_requirements(metrics, spray_gated=info.spray_gated,
                                has_holes=bool(info.holes_enu_m))
    return run, info, arrays, metrics, checks


def _assert_sprayed_only_over_the_field(mission, arrays):
    f = mission.field
    sprayable = Polygon(f.boundary_enu_m, [list(h) for h in f.holes_enu_m])
    on = arrays["spraying"] > 0.5
    x, y = arrays["pos_enu_x_m"][on], arrays["pos_enu_y_m"][on]
    assert on.any()
    assert shapely.contains_xy(sprayable, x, y).all()
    # and it was off in the turns, transits and at the lane-end stops (speed below 0.3 m/s)
    speed = np.hypot(arrays["vel_enu_x_m_s"], arrays["vel_enu_y_m_s"])
    assert (speed[on] >= 0.3).all()
    coverage_phase = arrays["phase"] == "coverage"
    assert (~on[coverage_phase]).sum() > 0.1 * coverage_phase.sum()


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", sorted(FIELDS))
def test_that_each_test_field_flies_with_full_coverage_and_no_spray_outside(name):
    mission = _mission(name)
    run, info, arrays, metrics, checks = _fly(mission)
    failed = [f"{c.name}={c.value:g} (limit {c.limit:g})" for c in checks if not c.passed]
    assert not failed, failed
    assert run.all_landed
    assert metrics.coverage_fraction >= 0.99
    assert metrics.spray_outside_max_m == 0.0
    assert ("spray_outside_field" in {c.name for c in checks})
    if mission.field.holes_enu_m:
        assert {c.name for c in checks} >= {"hole_intrusion"}
        assert metrics.hole_intrusion_max_m == 0.0
    _assert_sprayed_only_over_the_field(mission, arrays)
    for vid in mission.vehicle_ids:
        assert metrics.spray_switches[vid] >= run.plan.coverage.n_lanes // 2
        assert metrics.sprayed_length_m[vid] > 0.5 * metrics.spray_on_time_s[vid]
    print(f"\n{name}: coverage {100 * metrics.coverage_fraction:.2f} %, {run.plan.coverage.n_lanes}"
          f" lanes, mission {run.plan.end_s:.0f} s, sim {run.wall_time_s:.1f} s wall")


@pytest.mark.timeout(300)
def test_that_the_geojson_example_flies_in_sim_with_every_check():
    mission = load_mission(ROOT / "missions" / "examples" / "hofacker.yaml")
    assert mission.field.source is not None and mission.field.holes_enu_m
    assert [o.id for o in mission.obstacles] == ["pear_tree"]
    run, info, arrays, metrics, checks = _fly(mission)
    failed = [f"{c.name}={c.value:g} (limit {c.limit:g})" for c in checks if not c.passed]
    assert not failed, failed
    assert metrics.coverage_fraction >= 0.99 and run.all_landed
    _assert_sprayed_only_over_the_field(mission, arrays)
    # the coverage figure counts only sprayed samples: without them it would be 0
    no_spray = dict(arrays)
    no_spray["spraying"] = np.zeros_like(arrays["spraying"])
    assert compute_metrics(no_spray, info).coverage_fraction == 0.0
    # ... and the whole-phase flag (spraying in turns and transits too) breaks the check
    everywhere = dict(arrays)
    everywhere["spraying"] = (arrays["phase"] == "coverage").astype(float)
    m_all = compute_metrics(everywhere, info)
    assert m_all.spray_outside_max_m > 0.2
    bad = {c.name: c for c in check_requirements(m_all, spray_gated=True, has_holes=True)}
    assert not bad["spray_outside_field"].passed
