"""Tier 1: field boundaries from GeoJSON, KML and QGroundControl .plan files, WGS-84 -> mission
ENU with pymap3d, holes and point obstacles, and the errors that name file and feature."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from _field_files import (
    HOME,
    geojson_point,
    geojson_polygon,
    lat_lon,
    mission_dict,
    write_geojson,
    write_kml,
    write_qgc_plan,
)
from pymap3d import vincenty

from companion.cli import main
from companion.errors import MissionError
from companion.fields import geodesy
from companion.mission import load_mission, mission_from_dict

ROOT = Path(__file__).resolve().parents[2]
HOFACKER = ROOT / "missions" / "examples" / "hofacker.yaml"
OUTER = [(0.0, 0.0), (30.0, 0.0), (30.0, 20.0), (0.0, 20.0)]
POND = [(12.0, 8.0), (18.0, 8.0), (18.0, 12.0), (12.0, 12.0)]


def _load(tmp_path: Path, boundary, **extra):
    return mission_from_dict(mission_dict(boundary, **extra), source=str(tmp_path / "m.yaml"))


def _ring_matches(ring, expected, tol_m):
    got = np.asarray(ring)
    for p in expected:   # every expected vertex is a vertex of the imported ring
        assert np.min(np.hypot(*(got - np.asarray(p)).T)) < tol_m, (p, got)


# --------------------------------------------------------------------------------- geodesy
def test_that_enu_from_pymap3d_matches_wgs84_geodesics_and_round_trips():
    origin = load_mission(HOFACKER).field.geodetic_origin
    lat, lon = lat_lon(300.0, -400.0)          # 500 m away: bigger than any field here
    xy = geodesy.wgs84_to_enu([lat], [lon], origin)[0]
    # (lat_lon() lifts the point 2 cm into the tangent plane: 1 um of horizontal shift)
    assert xy == pytest.approx([300.0, -400.0], abs=1e-5)
    d, _ = vincenty.vdist(origin.lat_deg, origin.lon_deg, lat, lon)
    # the planar distance of the field at 488 m is the geodesic scaled by (R + h) / R
    assert math.hypot(*xy) == pytest.approx(d * (1 + 488.0 / 6.37e6), abs=2e-3)
    err = geodesy.conversion_error([lat], [lon], [xy], origin)
    assert err.horizontal_m < 1e-3 and err.roundtrip_m < 1e-6
    assert err.vertical_m == pytest.approx(500.0 ** 2 / (2 * 6.37e6), rel=0.02)   # d^2 / 2R
    assert err.flight_frame_m < 1e-6   # companion.frames agrees with pymap3d


# --------------------------------------------------------------------------------- formats
def test_that_the_hofacker_example_imports_with_its_pond_and_error_bound():
    m = load_mission(HOFACKER)
    f = m.field
    assert f.source is not None and f.source.format == "geojson"
    assert f.source.feature == "feature 0 ('hofacker')"
    # the file was written from these ENU vertices rounded to 1e-7 deg (1.1 cm)
    _ring_matches(f.boundary_enu_m, [(4.0, 2.0), (35.5, 3.5), (37.0, 16.0), (33.0, 25.5),
                                     (6.5, 24.0), (3.0, 13.0)], 0.02)
    assert len(f.holes_enu_m) == 1
    _ring_matches(f.holes_enu_m[0], [(21.5, 12.0), (25.0, 11.2), (27.3, 13.0)], 0.02)
    assert f.sprayable_area_m2 == pytest.approx(f.area_m2 - f.holes_area_m2)
    assert 600.0 < f.sprayable_area_m2 < 700.0
    assert f.source.conversion_error_m < 1e-3


@pytest.mark.parametrize("fmt", ["geojson", "kml", "plan"])
def test_that_geojson_kml_and_qgc_plan_give_the_same_field(tmp_path, fmt):
    trees = [("tree1", 5.0, 5.0, 0.4)]
    if fmt == "geojson":
        path = write_geojson(tmp_path / "f.geojson", geojson_polygon(OUTER, [POND]),
                             geojson_point(5.0, 5.0, "tree1", radius_m=0.4))
    elif fmt == "kml":
        path = write_kml(tmp_path / "f.kml", OUTER, [POND], trees)
    else:
        path = write_qgc_plan(tmp_path / "f.plan", OUTER, [POND], [(5.0, 5.0, 0.4)])
    m = _load(tmp_path, path.name)
    _ring_matches(m.field.boundary_enu_m, OUTER, 1e-6)
    _ring_matches(m.field.holes_enu_m[0], POND, 1e-6)
    assert m.field.area_m2 == pytest.approx(600.0, abs=1e-4)
    assert m.field.sprayable_area_m2 == pytest.approx(576.0, abs=1e-4)
    (ob,) = m.obstacles
    assert ob.center_enu_m == pytest.approx((5.0, 5.0), abs=1e-6) and ob.radius_m == 0.4
    assert ob.height_m == 5.0 and ob.influence_distance_m == 1.5    # the defaults


def test_that_point_properties_and_obstacle_defaults_are_used(tmp_path):
    write_geojson(tmp_path / "f.geojson", geojson_polygon(OUTER),
                  geojson_point(5.0, 5.0, "old oak", radius_m=1.0, height_m=12.0),
                  geojson_point(25.0, 15.0, "pole", radius_m=0.2))
    m = _load(tmp_path, {"file": "f.geojson", "obstacle_height_m": 3.0,
                         "obstacle_influence_distance_m": 2.0})
    oak, pole = m.obstacles
    assert oak.id == "old_oak" and oak.height_m == 12.0 and oak.influence_distance_m == 2.0
    assert pole.id == "pole" and pole.height_m == 3.0


def test_that_the_importer_gives_the_missions_one_obstacle_type(tmp_path):
    """The file's points come out as companion.obstacle.Obstacle (no importer-only record),
    with the caller's defaults where a point has no height / influence of its own, and the
    mission keeps exactly those objects."""
    from companion.fields import import_field
    from companion.mission.schema import GeodeticOrigin
    from companion.obstacle import Obstacle

    path = write_geojson(tmp_path / "f.geojson", geojson_polygon(OUTER),
                         geojson_point(5.0, 5.0, "oak", radius_m=1.0, height_m=12.0),
                         geojson_point(25.0, 15.0, "pole", radius_m=0.2))
    origin = GeodeticOrigin(*HOME)
    oak, pole = import_field(path, origin).obstacles
    assert type(oak) is Obstacle and type(pole) is Obstacle
    assert (oak.height_m, oak.influence_distance_m) == (12.0, 0.0)
    assert pole.height_m == math.inf                         # unknown unless the caller says
    _oak, pole = import_field(path, origin, obstacle_height_m=3.0,
                              obstacle_influence_distance_m=2.0).obstacles
    assert pole == Obstacle(pole.center_enu_m, 0.2, 3.0, 2.0, "pole")
    m = _load(tmp_path, {"file": "f.geojson", "obstacle_height_m": 3.0,
                         "obstacle_influence_distance_m": 2.0})
    assert m.obstacles[1] == pole


def test_that_a_feature_is_chosen_by_name_or_index(tmp_path):
    small = [(0.0, 0.0), (12.0, 0.0), (12.0, 9.0), (0.0, 9.0)]
    write_geojson(tmp_path / "f.geojson", geojson_polygon(OUTER, name="north"),
                  geojson_polygon(small, name="south"))
    assert _load(tmp_path, {"file": "f.geojson", "feature": "south"}).field.area_m2 == \
        pytest.approx(108.0, abs=1e-4)
    assert _load(tmp_path, {"file": "f.geojson", "feature": 0}).field.area_m2 == \
        pytest.approx(600.0, abs=1e-4)
    with pytest.raises(MissionError, match=r"field.boundary: f.geojson: 2 polygons \(feature 0 "
                                           r"\('north'\), feature 1 \('south'\)\); choose"):
        _load(tmp_path, "f.geojson")
    with pytest.raises(MissionError, match=r"no polygon feature 'east'"):
        _load(tmp_path, {"file": "f.geojson", "feature": "east"})


def test_that_a_mission_file_finds_its_field_file_relative_to_itself(tmp_path):
    (tmp_path / "fields").mkdir()
    write_geojson(tmp_path / "fields" / "f.geojson", geojson_polygon(OUTER))
    import yaml

    (tmp_path / "m.yaml").write_text(yaml.safe_dump(mission_dict("fields/f.geojson")))
    assert load_mission(tmp_path / "m.yaml").field.area_m2 == pytest.approx(600.0, abs=1e-4)


# --------------------------------------------------------------------------------- errors
BOWTIE = [(0.0, 0.0), (20.0, 20.0), (20.0, 0.0), (0.0, 20.0)]


@pytest.mark.parametrize("features, match", [
    ([geojson_polygon(BOWTIE, name="bow")],
     r"f.geojson feature 0 \('bow'\): outer ring: self-intersecting: edge \d .* crosses edge"),
    ([geojson_polygon(OUTER, [[(40.0, 5.0), (45.0, 5.0), (45.0, 9.0)]])],
     r"f.geojson feature 0 \('plot'\): hole 1 lies outside the field"),
    ([geojson_polygon(OUTER, [[(25.0, 5.0), (35.0, 5.0), (35.0, 9.0), (25.0, 9.0)]])],
     r"hole 1 crosses the field boundary \(20.00 m\^2 of it outside"),
    ([geojson_polygon(OUTER, [POND, [(14.0, 9.0), (20.0, 9.0), (20.0, 14.0)]])],
     r"holes 1 and 2 overlap"),
    ([geojson_polygon(OUTER, [[(5.0, 5.0), (10.0, 10.0), (10.0, 5.0), (5.0, 10.0)]])],
     r"hole 1: self-intersecting"),
    ([{"type": "Feature", "properties": {"name": "road"},
       "geometry": {"type": "LineString", "coordinates": [[8.5, 47.3], [8.6, 47.3]]}}],
     r"feature 0 \('road'\): geometry type 'LineString' is not a field"),
    ([geojson_polygon(OUTER), geojson_point(5.0, 5.0, "tree")],
     r"feature 1 \('tree'\): a Point is an obstacle and needs a radius_m property"),
    ([geojson_polygon([(0.0, 0.0), (3.0, 0.0), (3.0, 30.0), (0.0, 30.0)], name="strip")],
     r"f.geojson feature 0 \('strip'\): too small for the formation: the widest circle that "
     r"fits in the field is 3.00 m across, the formation needs 3.60 m"),
])
def test_that_bad_field_files_are_refused_naming_file_and_feature(tmp_path, features, match):
    write_geojson(tmp_path / "f.geojson", *features)
    with pytest.raises(MissionError, match=r"^field.boundary: (f.geojson )?.*" + match):
        _load(tmp_path, "f.geojson")


def test_that_a_multipolygon_needs_one_part_and_swapped_coordinates_are_caught(tmp_path):
    poly = geojson_polygon(OUTER)
    rings = poly["geometry"]["coordinates"]
    poly["geometry"] = {"type": "MultiPolygon", "coordinates": [rings, rings]}
    write_geojson(tmp_path / "multi.geojson", poly)
    with pytest.raises(MissionError, match=r"multi.geojson feature 0 \('plot'\): MultiPolygon "
                                           r"with 2 parts"):
        _load(tmp_path, "multi.geojson")
    poly["geometry"] = {"type": "MultiPolygon", "coordinates": [rings]}
    write_geojson(tmp_path / "one.geojson", poly)
    assert _load(tmp_path, "one.geojson").field.area_m2 == pytest.approx(600.0, abs=1e-4)
    swapped = geojson_polygon(OUTER)
    swapped["geometry"]["coordinates"] = [[[la, lo] for lo, la in r]
                                          for r in swapped["geometry"]["coordinates"]]
    write_geojson(tmp_path / "swapped.geojson", swapped)
    with pytest.raises(MissionError, match=r"swapped.geojson feature 0 \('plot'\): vertex 0 "
                                           r"\(8.54.*\) is \d+.* km from field.geodetic_origin"):
        _load(tmp_path, "swapped.geojson")


def test_that_unreadable_files_and_keys_are_named(tmp_path):
    (tmp_path / "bad.geojson").write_text("{not json")
    with pytest.raises(MissionError, match=r"field.boundary: bad.geojson: invalid JSON"):
        _load(tmp_path, "bad.geojson")
    with pytest.raises(MissionError, match=r"field.boundary: missing.kml: cannot read field file"):
        _load(tmp_path, "missing.kml")
    (tmp_path / "f.shp").write_text("")
    with pytest.raises(MissionError, match=r"unknown field file type '.shp'"):
        _load(tmp_path, "f.shp")
    write_geojson(tmp_path / "f.geojson", geojson_polygon(OUTER))
    d = mission_dict("f.geojson")
    d["field"]["boundary_enu_m"] = OUTER
    with pytest.raises(MissionError, match=r"field.boundary: give either boundary"):
        mission_from_dict(d, source=str(tmp_path / "m.yaml"))
    with pytest.raises(MissionError, match=r"field.boundary.layer: unknown key"):
        _load(tmp_path, {"file": "f.geojson", "layer": 1})
    (tmp_path / "t.kml").write_text(
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><name>track</name>'
        "<LineString><coordinates>8.5,47.3 8.6,47.3</coordinates></LineString></Placemark></kml>")
    with pytest.raises(MissionError, match=r"t.kml placemark 0 \('track'\): geometry "
                                           r"<LineString> is not a field"):
        _load(tmp_path, "t.kml")


def test_that_hand_typed_holes_are_checked_like_file_holes(tmp_path):
    d = mission_dict(None)
    del d["field"]["boundary"]
    d["field"]["boundary_enu_m"] = OUTER
    d["field"]["holes_enu_m"] = [POND]
    m = mission_from_dict(d)
    assert m.field.holes_area_m2 == pytest.approx(24.0)
    d["field"]["holes_enu_m"] = [[(28.0, 5.0), (33.0, 5.0), (33.0, 9.0)]]
    with pytest.raises(MissionError, match=r"^field.holes_enu_m: hole 1 crosses the field"):
        mission_from_dict(d)


def test_that_companion_check_prints_area_in_m2_and_ha_and_the_error_bound(capsys):
    assert main(["check", str(HOFACKER)]) == 0
    out = capsys.readouterr().out
    m = load_mission(HOFACKER)
    f = m.field
    assert f"area {f.area_m2:.1f} m^2 = {f.area_m2 / 1e4:.4f} ha minus 1 hole(s) of " \
           f"{f.holes_area_m2:.1f} m^2 (no-fly, no-spray): sprayable area " \
           f"{f.sprayable_area_m2:.1f} m^2 = {f.sprayable_area_m2 / 1e4:.4f} ha" in out
    assert "fields/hofacker.geojson (geojson)" in out
    assert f"conversion error bound: {m.field.source.conversion_error_m * 1000:.3f} mm" in out


def test_that_pymap3d_is_what_the_import_uses(monkeypatch, tmp_path):
    """The field import goes through pymap3d (a maintained library), not companion.frames."""
    calls = []
    real = pymap3d.geodetic2enu

    def spy(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(geodesy.pymap3d, "geodetic2enu", spy)
    write_geojson(tmp_path / "f.geojson", geojson_polygon(OUTER))
    _load(tmp_path, "f.geojson")
    assert calls
    json.dumps(HOME)
