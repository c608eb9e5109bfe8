"""Writers of field files (GeoJSON, KML, QGroundControl .plan) for the field-import tests, from
rings given in mission ENU metres around the PX4 SITL home (converted with pymap3d)."""

from __future__ import annotations

import json
from pathlib import Path

import pymap3d

HOME = (47.397742, 8.545594, 488.0)


def lat_lon(e: float, n: float, home=HOME) -> tuple[float, float]:
    lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *home)
    return float(lat), float(lon)


def _closed_lon_lat(ring):
    pts = [[lat_lon(*p)[1], lat_lon(*p)[0]] for p in ring]
    return pts + [pts[0]]


def geojson_polygon(outer, holes=(), name="plot", props=None) -> dict:
    return {"type": "Feature", "properties": {"name": name, **(props or {})},
            "geometry": {"type": "Polygon",
                         "coordinates": [_closed_lon_lat(outer)]
                         + [_closed_lon_lat(h) for h in holes]}}


def geojson_point(e, n, name="tree", **props) -> dict:
    lat, lon = lat_lon(e, n)
    return {"type": "Feature", "properties": {"name": name, **props},
            "geometry": {"type": "Point", "coordinates": [lon, lat]}}


def write_geojson(path: Path, *features) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": list(features)}))
    return path


def write_kml(path: Path, outer, holes=(), points=()) -> Path:
    def coords(ring):
        pts = [lat_lon(*p) for p in ring] + [lat_lon(*ring[0])]
        return " ".join(f"{lo!r},{la!r},0" for la, lo in pts)

    inner = "".join(f"<innerBoundaryIs><LinearRing><coordinates>{coords(h)}</coordinates>"
                    "</LinearRing></innerBoundaryIs>" for h in holes)
    pms = "".join(
        f"<Placemark><name>{name}</name><ExtendedData><Data name=\"radius_m\"><value>{r}"
        f"</value></Data></ExtendedData><Point><coordinates>{lat_lon(e, n)[1]!r},"
        f"{lat_lon(e, n)[0]!r},0</coordinates></Point></Placemark>"
        for name, e, n, r in points)
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2">'
        "<Document><Placemark><name>plot</name><Polygon><outerBoundaryIs><LinearRing>"
        f"<coordinates>{coords(outer)}</coordinates></LinearRing></outerBoundaryIs>{inner}"
        f"</Polygon></Placemark>{pms}</Document></kml>")
    return path


def write_qgc_plan(path: Path, outer, holes=(), circles=()) -> Path:
    def ring(r):
        return [list(lat_lon(*p)) for p in r]

    survey = {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
              "polygon": ring(outer)}
    fence = {"version": 2, "circles": [
        {"inclusion": False, "version": 1,
         "circle": {"center": list(lat_lon(e, n)), "radius": r}} for e, n, r in circles],
        "polygons": [{"inclusion": False, "version": 1, "polygon": ring(h)} for h in holes]}
    path.write_text(json.dumps({"fileType": "Plan", "version": 1, "groundStation": "test",
                                "mission": {"items": [survey]}, "geoFence": fence}))
    return path


def mission_dict(boundary, **field_extra) -> dict:
    """A minimal 3-vehicle line-formation mission whose field is ``boundary``."""
    return {
        "schema_version": 1, "name": "imported",
        "field": {"boundary": boundary, "working_height_m": 2.0, "swath_width_m": 1.6,
                  "lane_overlap_m": 0.3, **field_extra},
        "vehicles": [
            {"id": "uav1", "role": "leader", "start_enu_m": [2.0, 2.0, 0.0]},
            {"id": "uav2", "role": "follower", "start_enu_m": [2.0, 1.0, 0.0]},
            {"id": "uav3", "role": "follower", "start_enu_m": [2.0, 3.0, 0.0]}],
        "formation": {"offsets_enu_m": {"uav1": [0, 0, 0], "uav2": [0, -1, 0],
                                        "uav3": [0, 1, 0]},
                      "receive_from": {"uav2": {"uav1": 1.0}, "uav3": {"uav2": 1.0}}},
    }
