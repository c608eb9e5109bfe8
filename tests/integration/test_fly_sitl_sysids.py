"""Tier 3 (MAVLink): ``companion fly --sitl --sitl-thread`` with system ids that are neither
consecutive nor in order (1, 5, 3) flies the mission (it printed a ValueError traceback and
exited 1, the 'requirements failed' status, before any plant started).

The real CLI as a subprocess against its own in-thread plant on free loopback ports, in
lockstep (deterministic); a short field so the flight takes seconds of vehicle time.
"""

from __future__ import annotations

import sys

import pytest
from pymavlink import mavutil

from _fly_cli import mission_variant, run_cli, tlog_messages

SYSIDS = (1, 5, 3)


def _short_with_sysids(doc: dict) -> None:
    doc["name"] = "sysids153"
    # 4 m square: the formation (2 m wide plus a 1.6 m swath) needs 3.6 m across the lanes
    doc["field"]["boundary_enu_m"] = [[0.0, -2.0], [4.0, -2.0], [4.0, 2.0], [0.0, 2.0]]
    doc["field"]["working_height_m"] = 1.0
    doc["obstacles"] = []
    doc["timing"]["hover_after_takeoff_s"] = 0.5
    doc["vehicles"][1]["start_enu_m"] = [-1.0, -1.5, 0.01]
    doc["vehicles"][2]["start_enu_m"] = [-1.0, 1.5, 0.01]
    for v, sysid in zip(doc["vehicles"], SYSIDS):
        v["mavlink"]["system_id"] = sysid


def _heartbeat_sources(out) -> set[int]:
    return {m.get_srcSystem() for m in tlog_messages(out, "HEARTBEAT")
            if m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4}


@pytest.mark.timeout(300)
def test_that_sitl_in_a_thread_flies_vehicles_with_unordered_system_ids(tmp_path):
    mission = mission_variant(tmp_path, _short_with_sysids)
    out = tmp_path / "out"
    run = run_cli([sys.executable, "-m", "companion.cli", "fly", str(mission), "--sitl",
                   "--sitl-thread", "--lockstep", "--out", str(out), "--quiet", "--no-plots"],
                  280)
    assert "Traceback" not in run.stderr, run
    assert run.returncode == 0, run
    assert run.stdout.startswith("flight: COMPLETED"), run
    for vid in ("uav1", "uav2", "uav3"):
        assert f"  {vid}: landed" in run.stdout, run
    assert _heartbeat_sources(out) == set(SYSIDS)
    assert (out / "summary.json").exists()
