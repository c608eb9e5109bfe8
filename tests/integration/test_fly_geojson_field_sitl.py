"""Tier 3 (MAVLink): the GeoJSON-field example (missions/examples/hofacker.yaml) flown by the real
CLI, `companion fly --sitl --lockstep --gcs-port P`, end to end: every check of the report
passes (coverage >= 99 % of the sprayable area counted from the sprayed samples, no spraying
outside the field or over the pond, nobody in the pond), every spray switch went out as
MAV_CMD_DO_SET_ACTUATOR and was acknowledged, the plant recorded exactly those commands while
armed, and what a ground station on UDP port P receives (QGroundControl listens on 14550) puts
the vehicles on their flown tracks over the field (GLOBAL_POSITION_INT read back with the
field's own WGS-84 conversion)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from shapely.geometry import LineString, Point, Polygon

from companion.fields.geodesy import wgs84_to_enu
from companion.mission import load_mission
from companion.report import TickLog

ROOT = Path(__file__).resolve().parents[2]
HOFACKER = ROOT / "missions" / "examples" / "hofacker.yaml"


class _GroundStation(threading.Thread):
    """A QGroundControl stand-in: binds the GCS port and keeps every GLOBAL_POSITION_INT."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        self.positions: dict[int, list[tuple[float, float, float]]] = {}
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            msg = self.conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
            if msg is not None:
                self.positions.setdefault(msg.get_srcSystem(), []).append(
                    (msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt * 1e-3))


@pytest.mark.timeout(1500)
def test_that_the_geojson_example_flies_through_sitl_with_spraying_and_a_ground_station(
        tmp_path):
    from sim_bridge.config import free_udp_port_block

    port = free_udp_port_block(1, start=27000)
    gcs = _GroundStation(port)
    gcs.start()
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "companion.cli", "fly", str(HOFACKER), "--sitl", "--lockstep",
             "--gcs-port", str(port), "--out", str(out), "--quiet", "--no-plots"],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=1400)
    finally:
        gcs.stop.set()
        gcs.join(5)
        gcs.conn.close()
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    failed = [c for c in summary["checks"] if not c["passed"]]
    assert not failed and summary["all_passed"], failed
    names = {c["name"] for c in summary["checks"]}
    assert {"spray_outside_field", "hole_intrusion", "coverage"} <= names
    assert summary["metrics"]["coverage_fraction"] >= 0.99

    mission = load_mission(HOFACKER)
    # spraying: every switch commanded with DO_SET_ACTUATOR, acknowledged, seen by the plant
    sprays, plant = summary["spray_commands"], summary["plant_payload_records"]
    for v in mission.vehicles:
        s = sprays[v.id]
        assert s["switches"] >= 2 * 10 and s["accepted"] == s["switches"], s
        assert s["refused"] == 0 and s["no_ack"] == 0
        values = [e["value"] for e in s["events"]]
        assert values[0] == 1.0 and values[-1] == -1.0
        assert all(a != b for a, b in zip(values, values[1:]))        # on, off, on, ...
        recs = plant[f"sysid{v.mavlink.system_id}"]
        assert [r["command"] for r in recs] == [187] * len(recs)
        assert [r["params"][0] for r in recs] == values               # nothing lost or extra
        assert all(r["armed"] and r["result"] == 0 and r["params"][1:6] == [None] * 5
                   for r in recs)
        on_log = summary["metrics"]["spray_switches"][v.id]
        assert on_log == sum(values[k] == 1.0 for k in range(len(values)))

    # the ground station saw the vehicles on their flown tracks, over the field
    log = TickLog.from_csv(out / "log.csv").to_arrays()
    f = mission.field
    fence = Polygon(f.boundary_enu_m).buffer(mission.safety.geofence_margin_m)
    for v in mission.vehicles:
        got = np.asarray(gcs.positions.get(v.mavlink.system_id, []))
        assert len(got) > 200, (v.id, len(got))
        airborne = got[got[:, 2] > 1.5]
        xy = wgs84_to_enu(airborne[:, 0], airborne[:, 1], f.geodetic_origin)
        rows = log["vehicle"] == v.id
        track = LineString(np.column_stack([log["pos_enu_x_m"][rows], log["pos_enu_y_m"][rows]]))
        d = np.array([track.distance(Point(p)) for p in xy[::5]])
        assert np.percentile(d, 99) < 0.05 and d.max() < 0.15, (v.id, d.max())
        assert all(fence.covers(Point(p)) for p in xy)
        # and over the field: most of what it shows is above the sprayable area (the rest:
        # lane ends, turns and transits at the boundary)
        sprayable = Polygon(f.boundary_enu_m, [list(h) for h in f.holes_enu_m])
        assert np.mean([sprayable.covers(Point(p)) for p in xy]) > 0.6
