"""Separation compares positions of one instant (the 0.42 m artefact of docs/reliability.md).

After a telemetry outage the vehicles' estimates come back one at a time: for a tick one row
holds a new position and another the one from before the outage.  The runner's separation
rule, the log (``state_lag_s``) and the separation metric predict the older estimate along
its velocity to the newer one's time, at most 1 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import pilot as _pl
from companion.offboard.safety import SafetyLimits, check_safety
from companion.offboard.state_estimate import VehicleStateEstimate
from companion.recording import TickRecorder
from companion.report.log import TickLog
from companion.report.metrics import align_fleet, positions_at_tick_instant


def _est(vid, t_s, pos, vel):
    z = np.zeros(3)
    return VehicleStateEstimate(vid, t_s, np.array(pos, float), np.array(vel, float), z, z, z)


LIMITS = SafetyLimits(min_separation_m=0.7)


def test_that_a_fresh_and_a_stale_estimate_are_compared_at_one_instant():
    """Both fly +y at 0.84 m/s, 1.0 m apart; b's estimate is 0.5 s old, so as logged b is
    0.42 m behind where it is and 0.58 m from a (the old rule: a violation)."""
    a = _est("a", 10.0, (0.0, 1.0, 3.0), (0.0, 0.84, 0.0))
    b = _est("b", 9.5, (0.0, 1.0 - 1.0 - 0.42, 3.0), (0.0, 0.84, 0.0))
    assert check_safety(LIMITS, "a", a, [b]) is None
    assert check_safety(LIMITS, "b", b, [a]) is None


def test_that_a_stale_estimate_predicted_into_a_conflict_is_one():
    """b is 1.5 m away as last heard 0.5 s ago, but flying at a at 2 m/s: now 0.5 m away."""
    a = _est("a", 10.0, (0.0, 0.0, 3.0), (0.0, 0.0, 0.0))
    b = _est("b", 9.5, (1.5, 0.0, 3.0), (-2.0, 0.0, 0.0))
    msg = check_safety(LIMITS, "a", a, [b])
    assert msg is not None and "separation: 0.50 m from b" in msg


def test_that_the_prediction_stops_after_one_second():
    a = _est("a", 10.0, (0.0, 0.0, 3.0), (0.0, 0.0, 0.0))
    b = _est("b", 5.0, (3.0, 0.0, 3.0), (-2.0, 0.0, 0.0))     # 5 s old: moved 2 m, not 10
    assert check_safety(LIMITS, "a", a, [b]) is None
    b_nearer = _est("b", 5.0, (2.5, 0.0, 3.0), (-2.0, 0.0, 0.0))
    assert "0.50 m" in check_safety(LIMITS, "a", a, [b_nearer])


def _log_with_lag(lag_b):
    log = TickLog(("a", "b"), capacity_ticks=4)
    for k, t in enumerate((0.0, 0.01)):
        pos = np.array([[0.0, 1.0 + 0.0084 * k, 3.0], [0.0, -0.42, 3.0]])
        vel = np.array([[0.0, 0.84, 0.0], [0.0, 0.84, 0.0]])
        log.append_tick(t, "coverage", pos_enu_m=pos, vel_enu_m_s=vel,
                        state_lag_s=np.array([0.0, lag_b]))
    return log.to_arrays()


def test_that_the_metric_predicts_a_lagging_row_to_the_tick_instant():
    p = positions_at_tick_instant(align_fleet(_log_with_lag(0.5), ("a", "b")))
    assert p[0, 1] == pytest.approx([0.0, 0.0, 3.0])
    assert p[0, 0] == pytest.approx([0.0, 1.0, 3.0])
    old = positions_at_tick_instant(align_fleet(_log_with_lag(0.0), ("a", "b")))
    assert math.dist(old[0, 0], old[0, 1]) == pytest.approx(1.42)


def test_that_a_log_without_the_column_is_read_as_no_lag(tmp_path):
    arrays = _log_with_lag(0.5)
    del arrays["state_lag_s"]
    p = positions_at_tick_instant(align_fleet(arrays, ("a", "b")))
    assert p[0, 1] == pytest.approx([0.0, -0.42, 3.0])


def test_that_the_recorder_writes_the_lag_and_zero_without_one():
    rec = TickRecorder(("a", "b"), "a", [], 40.0, capacity_ticks=4)
    rows = np.full((2, _pl.ROW_COLS), np.nan)
    rec.record_rows(0.0, "coverage", 1.0, np.zeros((2, 9)), rows)
    rec.record_rows(0.01, "coverage", 1.0, np.zeros((2, 9)), rows,
                    state_lag_s=np.array([0.0, 0.35]))
    assert rec.log.to_arrays()["state_lag_s"].tolist() == [0.0, 0.0, 0.0, 0.35]
