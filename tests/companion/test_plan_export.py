"""Tier 1: `companion plan MISSION --out DIR` writes the planned lanes and the field as
QGroundControl .plan files (survey + geofence, checked against the keys and versions QGC's
loaders require) and as GeoJSON; both convert back to the mission's ENU plan."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from _field_files import mission_dict
from _qgc_plan_schema import validate_plan
from shapely.geometry import Point, Polygon

from companion.cli import main
from companion.export import vehicle_tracks
from companion.fields.geodesy import wgs84_to_enu
from companion.mission import load_mission, mission_from_dict
from companion.plan import build_flight_plan

ROOT = Path(__file__).resolve().parents[2]
HOFACKER = ROOT / "missions" / "examples" / "hofacker.yaml"


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    assert main(["plan", str(HOFACKER), "--out", str(out)]) == 0
    mission = load_mission(HOFACKER)
    return mission, build_flight_plan(mission), out


def _enu(latlon, mission):
    a = np.asarray(latlon, dtype=float)
    return wgs84_to_enu(a[:, 0], a[:, 1], mission.field.geodetic_origin)


def test_that_every_vehicle_gets_a_plan_qgroundcontrol_would_open(written):
    mission, plan, out = written
    for v in mission.vehicles:
        doc = json.loads((out / f"hofacker-{v.id}.plan").read_text())
        assert validate_plan(doc) == [], v.id
        items = doc["mission"]["items"]
        assert [i.get("command", i.get("complexItemType")) for i in items] == [22, "survey", 21]
        fence = doc["geoFence"]
        assert [p["inclusion"] for p in fence["polygons"]] == [True, False]   # fence, pond
        assert [c["circle"]["radius"] for c in fence["circles"]] == [0.4]      # the pear tree


def test_that_the_validator_refuses_what_qgroundcontrol_refuses(written):
    mission, plan, out = written
    good = json.loads((out / "hofacker-uav1.plan").read_text())
    for path, value in [(("mission", "version"), 3),
                        (("mission", "items", 1, "splitConcavePolygons"), None),
                        (("mission", "items", 1, "TransectStyleComplexItem", "CameraCalc",
                          "DistanceMode"), None),
                        (("mission", "items", 1, "TransectStyleComplexItem", "Items", 0,
                          "params"), [0, 0]),
                        (("geoFence", "polygons", 0, "inclusion"), 1),
                        (("fileType",), "Mission")]:
        doc = copy.deepcopy(good)
        node = doc
        for key in path[:-1]:
            node = node[key]
        if value is None:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        assert validate_plan(doc), path


def test_that_the_plan_holds_the_vehicles_tracks_and_spray_switches(written):
    mission, plan, out = written
    tracks = vehicle_tracks(mission, plan)
    f = mission.field
    sprayable = Polygon(f.boundary_enu_m, [list(h) for h in f.holes_enu_m])
    for v in mission.vehicles:
        doc = json.loads((out / f"hofacker-{v.id}.plan").read_text())
        survey = doc["mission"]["items"][1]
        ts = survey["TransectStyleComplexItem"]
        # the survey polygon is the field; the drawn transects are this vehicle's path
        assert np.max(np.abs(_enu(survey["polygon"], mission)
                             - np.asarray(f.boundary_enu_m))) < 1e-3
        path = _enu(ts["VisualTransectPoints"], mission)
        assert np.max(np.hypot(*(path - tracks[v.id].path_xy_enu_m).T)) < 1e-3
        items = ts["Items"]
        sprays = [i for i in items if i["command"] == 187]
        assert len(sprays) == 2 * len(tracks[v.id].spray_xy_enu_m) > 0
        assert [s["params"][0] for s in sprays[:2]] == [1.0, -1.0]          # on, off, ...
        assert all(s["params"][1:6] == [None] * 5 and s["params"][6] == 0.0 for s in sprays)
        # each switch follows the waypoint where it happens: on over the field, off at its edge
        for k, it in enumerate(items):
            if it["command"] == 187:
                wp = items[k - 1]["params"]
                p = _enu([wp[4:6]], mission)[0]
                assert sprayable.buffer(1e-3).covers(Point(p))
        home = doc["mission"]["plannedHomePosition"]
        assert np.hypot(*(_enu([home[:2]], mission)[0] - np.asarray(v.start_enu_m[:2]))) < 1e-3


def test_that_a_written_plan_reads_back_as_the_same_field(written, tmp_path):
    mission, plan, out = written
    (tmp_path / "f.plan").write_text((out / "hofacker-uav1.plan").read_text())
    d = mission_dict("f.plan")
    d["vehicles"] = [{"id": v.id, "role": v.role, "start_enu_m": list(v.start_enu_m)}
                     for v in mission.vehicles]
    back = mission_from_dict(d, source=str(tmp_path / "m.yaml"))
    assert back.field.source.format == "qgc_plan"
    assert back.field.area_m2 == pytest.approx(mission.field.area_m2, abs=1e-2)
    assert back.field.holes_area_m2 == pytest.approx(mission.field.holes_area_m2, abs=1e-2)
    (tree,) = back.obstacles
    assert np.hypot(*(np.asarray(tree.center_enu_m)
                      - np.asarray(mission.obstacles[0].center_enu_m))) < 1e-3


def test_that_the_geojson_has_field_holes_obstacles_paths_and_spray_lanes(written):
    mission, plan, out = written
    doc = json.loads((out / "hofacker-plan.geojson").read_text())
    by_role: dict = {}
    for feat in doc["features"]:
        by_role.setdefault(feat["properties"]["role"], []).append(feat)
    (field,) = by_role["field"]
    rings = field["geometry"]["coordinates"]
    outer = _enu([[la, lo] for lo, la in rings[0]], mission)
    assert Polygon(outer).area == pytest.approx(mission.field.area_m2, abs=1e-2)
    assert len(rings) == 2                               # one hole
    assert field["properties"]["sprayable_area_m2"] == pytest.approx(
        mission.field.sprayable_area_m2, abs=1e-3)
    assert [o["properties"]["radius_m"] for o in by_role["obstacle"]] == [0.4]
    assert {p["properties"]["vehicle"] for p in by_role["path"]} == {"uav1", "uav2", "uav3"}
    f = mission.field
    sprayable = Polygon(f.boundary_enu_m, [list(h) for h in f.holes_enu_m]).buffer(1e-3)
    for s in by_role["spray"]:
        for line in s["geometry"]["coordinates"]:
            for p in _enu([[la, lo] for lo, la in line], mission):
                assert sprayable.covers(Point(p))
        assert s["properties"]["length_m"] > 100.0
    assert "NaN" not in json.dumps(doc)
