"""The one clearance function (companion.obstacle) and its four users agree.

Pinned values: a 0.5 m radius, 2 m high tree at (1, -2); points inside it, above it, beside it
and off its rim.  The users: the metrics (report), the runner's safety check, the APF field
kernel and the tick recorder's ``nearest_obstacle_m``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import pilot as _pl
from companion.guidance.apf import ApfParams, pack_obstacles, surface_clearance_m
from companion.obstacle import Obstacle, cylinder_distance, nearest_surface_distance_m
from companion.offboard.safety import SafetyLimits, check_safety
from companion.offboard.state_estimate import VehicleStateEstimate
from companion.recording import TickRecorder
from companion.report.info import MissionInfo
from companion.report.metrics import obstacle_clearance_m

TREE = Obstacle((1.0, -2.0), 0.5, 2.0, 1.5, "tree")

# (point, expected signed surface distance) [m]
CASES = [
    ((1.0, -2.0, 1.0), -0.5),                # on the axis, 1 m deep: the side is nearer
    ((1.2, -2.0, 1.8), -0.2),                # inside, just under the top: the top is nearer
    ((1.1, -2.0, 3.0), 1.0),                 # above the top disc
    ((4.0, 2.0, 1.0), 4.5),                  # beside, below the top: 5 m from the axis
    ((1.0 + 0.5 + 3.0, -2.0, 2.0 + 4.0), 5.0),   # off the rim: 3 m out, 4 m up
    ((1.5, -2.0, 2.0), 0.0),                 # on the rim
]


@pytest.mark.parametrize(("point", "expected"), CASES)
def test_that_the_kernel_its_py_func_and_the_object_api_pin_the_surface_distance(point,
                                                                                expected):
    args = (*point, *TREE.center_enu_m, TREE.radius_m, TREE.height_m)
    assert cylinder_distance(*args)[0] == pytest.approx(expected, abs=1e-12)
    assert cylinder_distance.py_func(*args)[0] == cylinder_distance(*args)[0]
    assert TREE.surface_distance_m(point) == cylinder_distance(*args)[0]


def test_that_an_unknown_height_is_as_tall_as_it_matters():
    tall = Obstacle((0.0, 0.0), 0.5)
    assert tall.surface_distance_m((2.0, 0.0, 100.0)) == pytest.approx(1.5)
    assert tall.surface_distance_m((0.0, 0.0, 100.0)) == pytest.approx(-0.5)


def test_that_the_nearest_of_several_and_none_are_handled():
    other = Obstacle((4.0, 2.0), 0.25, 3.0)
    d = nearest_surface_distance_m(np.array([[4.0, 2.0, 3.5], [1.0, -2.0, 2.5]]), [TREE, other])
    assert d == pytest.approx([0.5, 0.5])
    assert nearest_surface_distance_m(np.zeros((2, 3)), []).tolist() == [math.inf, math.inf]


def _safety_says(point, threshold_m: float) -> str | None:
    z = np.zeros(3)
    state = VehicleStateEstimate("a", 0.0, np.array(point, float), z, z, z, z)
    return check_safety(SafetyLimits(obstacles=(TREE,), min_obstacle_clearance_m=threshold_m),
                        "a", state, [])


def test_that_the_four_users_compute_the_same_clearance_for_the_same_points():
    pts = np.array([p for p, _e in CASES])
    expected = np.array([e for _p, e in CASES])
    # metrics
    info = MissionInfo(((-9, -9), (9, -9), (9, 9), (-9, 9)), (TREE,), ("a", "b"), "a", 1.0,
                       8.0, receive_weights={"b": {"a": 1.0}})
    metrics = obstacle_clearance_m(pts, info)
    # APF field kernel (real, not inflated, surface)
    packed = pack_obstacles([TREE], ApfParams(), inflate_m=0.0)
    apf = np.array([surface_clearance_m(p, packed) for p in pts])
    # tick recorder: one vehicle per point
    n = len(pts)
    rec = TickRecorder(tuple(f"v{i}" for i in range(n)), "v0",
                       [(*TREE.center_enu_m, TREE.radius_m, TREE.height_m)], 40.0,
                       capacity_ticks=2)
    states = np.zeros((n, 9))
    states[:, :3] = pts
    rec.record_rows(0.0, "coverage", 0.0, states, np.full((n, _pl.ROW_COLS), np.nan))
    logged = rec.log.to_arrays()["nearest_obstacle_m"]
    assert metrics == pytest.approx(expected, abs=1e-12)
    assert apf.tolist() == metrics.tolist()
    assert logged.tolist() == metrics.tolist()
    # safety: violated just above the clearance, not just below it
    for p, d in zip(pts, metrics):
        msg = _safety_says(p, d + 1e-9)
        assert msg is not None and "obstacle clearance" in msg, (p, msg)
        assert _safety_says(p, d - 1e-9) is None, p
