"""The recorder's informational distance columns agree with the metrics' definitions."""

from __future__ import annotations

import numpy as np
import pytest

from companion import pilot as _pl
from companion.obstacle import Obstacle
from companion.recording import TickRecorder
from companion.report.info import MissionInfo
from companion.report.metrics import obstacle_clearance_m


def test_that_nearest_obstacle_is_the_distance_to_the_cylinder_surface():
    """A vehicle 1 m above a 2 m high tree, and one beside it: the log's nearest_obstacle_m
    is the distance to the solid cylinder (the top disc above it), the metrics' clearance;
    the old 2-D value called the vehicle above the tree 0.5 m inside it."""
    tree = (0.0, 0.0, 0.5, 2.0)
    rec = TickRecorder(("a", "b"), "a", [tree], 40.0, capacity_ticks=4)
    states = np.zeros((2, 9))
    states[0, :3] = (0.0, 0.0, 3.0)             # over the tree's axis
    states[1, :3] = (3.0, 4.0, 1.0)             # 4.5 m from its side
    rows = np.full((2, _pl.ROW_COLS), np.nan)
    rec.record_rows(0.0, "coverage", 1.0, states, rows)
    logged = rec.log.to_arrays()["nearest_obstacle_m"]
    assert logged == pytest.approx([1.0, 4.5])
    info = MissionInfo(((-9, -9), (9, -9), (9, 9)), (Obstacle((0.0, 0.0), 0.5, 2.0),),
                       ("a", "b"), "a", 1.0, 8.0, receive_weights={"b": {"a": 1.0}})
    assert logged == pytest.approx(obstacle_clearance_m(states[:, :3], info))
