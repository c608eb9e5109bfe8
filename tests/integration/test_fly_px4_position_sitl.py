"""Tier 3 (MAVLink): ``companion fly --sitl --lockstep --law px4_position`` flies a short
field with PX4's own position control: the companion streams each vehicle's formation
reference as SET_POSITION_TARGET_LOCAL_NED (no SET_ATTITUDE_TARGET while flying), sim_bridge
runs its PX4 position controller on it, and the formation completes the mission and tracks.

The real CLI as a subprocess with its plant as a child process (``--sitl``), in lockstep.
"""

from __future__ import annotations

import json
import sys
from collections import Counter

import pytest

from _fly_cli import mission_variant, run_cli, tlog_sent


def _short(doc: dict) -> None:
    doc["name"] = "px4pos_short"
    # 4 m square: the formation (2 m wide plus a 1.6 m swath) needs 3.6 m across the lanes
    doc["field"]["boundary_enu_m"] = [[0.0, -2.0], [4.0, -2.0], [4.0, 2.0], [0.0, 2.0]]
    doc["field"]["working_height_m"] = 1.0
    doc["obstacles"] = []
    doc["timing"]["hover_after_takeoff_s"] = 0.5
    doc["vehicles"][1]["start_enu_m"] = [-1.0, -1.5, 0.01]
    doc["vehicles"][2]["start_enu_m"] = [-1.0, 1.5, 0.01]


@pytest.mark.timeout(300)
def test_that_px4_position_control_flies_the_mission_through_mavlink_and_tracks(tmp_path):
    mission = mission_variant(tmp_path, _short)
    out = tmp_path / "out"
    run = run_cli([sys.executable, "-m", "companion.cli", "fly", str(mission), "--sitl",
                   "--lockstep", "--law", "px4_position", "--out", str(out), "--quiet",
                   "--no-plots"], 280)
    assert "Traceback" not in run.stderr, run
    assert run.stdout.startswith("flight: COMPLETED"), run
    for vid in ("uav1", "uav2", "uav3"):
        assert f"  {vid}: landed" in run.stdout, run
    sent = Counter(m.get_type() for m in tlog_sent(out))
    # 100 Hz per vehicle for the whole flight (tens of seconds); attitude setpoints only on
    # the ground before FLYING and after the hand-over to Land
    assert sent["SET_POSITION_TARGET_LOCAL_NED"] > 3 * 100 * 10, sent
    summary = json.loads((out / "summary.json").read_text())
    m = summary["metrics"]
    assert m["mission_completed"] is True
    assert m["leader_tracking_rms_m"] < 0.3, m["leader_tracking_rms_m"]
    for vid in m["follower_ids"]:                  # eq. (11) error of each follower
        axes = m["formation"][vid]
        assert max(a["rms_m"] for a in axes.values()) < 0.15, (vid, axes)
    assert m["min_separation_m"] > 0.7
