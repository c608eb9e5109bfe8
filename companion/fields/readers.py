"""Field files -> WGS-84 features: GeoJSON, KML 2.2 and QGroundControl ``.plan``.

GeoJSON is RFC 7946; KML as Google Earth and QGroundControl export it; ``.plan`` gives the
survey polygon, geofence polygons and circles.

Everything is read into :class:`GeoPolygon` (outer ring + holes, ``(lat, lon)`` pairs in
degrees) and :class:`GeoPoint` (a point obstacle with a radius) records that know their
place in the file (``where``: "feature 2 ('pond')"), so that every later error can name it.
Problems of the file itself raise :class:`FieldFileError` with that place.

Coordinate order: GeoJSON and KML store ``lon, lat[, alt]``; QGroundControl stores
``[lat, lon(, alt)]``.  Altitudes are ignored (the field is flat at the mission origin).
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["FieldFileError", "GeoPolygon", "GeoPoint", "FieldFile", "read_field_file"]

LatLon = tuple[float, float]


class FieldFileError(ValueError):
    """A field file that cannot be used; ``where`` names the feature (or is empty)."""

    def __init__(self, where: str, problem: str) -> None:
        super().__init__(f"{where}: {problem}" if where else problem)
        self.where = where
        self.problem = problem


@dataclass(frozen=True, slots=True)
class GeoPolygon:
    """A polygon feature: outer ring and holes, each a list of ``(lat, lon)`` [deg].

    The rings are open (the closing vertex removed).
    """

    where: str                       # "feature 0 ('north plot')"
    name: str | None
    index: int                       # position among the file's features
    outer: tuple[LatLon, ...]
    holes: tuple[tuple[LatLon, ...], ...] = ()


@dataclass(frozen=True, slots=True)
class GeoPoint:
    """A point obstacle (tree, pole) with a radius [m] and optional height / influence [m]."""

    where: str
    name: str | None
    index: int
    lat_lon: LatLon
    radius_m: float
    height_m: float | None = None
    influence_distance_m: float | None = None


@dataclass(frozen=True, slots=True)
class FieldFile:
    """What a field file holds: its format, polygon features and point obstacles."""

    path: Path
    format: str                      # "geojson" | "kml" | "qgc_plan"
    polygons: tuple[GeoPolygon, ...]
    points: tuple[GeoPoint, ...] = ()
    extra_holes: tuple[tuple[tuple[LatLon, ...], str], ...] = field(default=())
    # ^ (ring, where): no-fly polygons kept apart from the field (QGC exclusion fences)


def read_field_file(path: str | Path) -> FieldFile:
    """Read a field file, choosing the format by extension (.geojson/.json, .kml, .plan).

    Raises ``FieldFileError`` (bad content, naming the feature) or ``OSError``.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext in (".geojson", ".json"):
        return _read_geojson(p)
    if ext == ".kml":
        return _read_kml(p)
    if ext == ".plan":
        return _read_qgc_plan(p)
    raise FieldFileError("", f"unknown field file type {ext!r}: use .geojson (or .json), "
                             ".kml or a QGroundControl .plan")


# ------------------------------------------------------------------------------- helpers
def _where(kind: str, index: int, name: str | None) -> str:
    return f"{kind} {index}" + (f" ({name!r})" if name else "")


def _number(v: Any, where: str, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise FieldFileError(where, f"{what} must be a finite number (got {v!r})")
    return float(v)


def _lat_lon(lat: Any, lon: Any, where: str, what: str) -> LatLon:
    la = _number(lat, where, f"{what} latitude")
    lo = _number(lon, where, f"{what} longitude")
    if not -90.0 <= la <= 90.0:
        raise FieldFileError(where, f"{what}: latitude {la:g} is outside [-90, 90] "
                                    "(longitude and latitude swapped?)")
    if not -180.0 <= lo <= 180.0:
        raise FieldFileError(where, f"{what}: longitude {lo:g} is outside [-180, 180]")
    return la, lo


def _open_ring(pts: list[LatLon], where: str, what: str) -> tuple[LatLon, ...]:
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]                     # GeoJSON and KML close their rings
    if len(pts) < 3:
        raise FieldFileError(where, f"{what} needs at least 3 distinct vertices "
                                    f"(got {len(pts)})")
    return tuple(pts)


def _positive(v: Any, where: str, what: str) -> float:
    x = _number(v, where, what)
    if not x > 0.0:
        raise FieldFileError(where, f"{what} must be > 0 (got {x:g})")
    return x


# ------------------------------------------------------------------------------- GeoJSON
def _read_json(p: Path) -> Any:
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise FieldFileError("", f"not UTF-8 text ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise FieldFileError("", f"invalid JSON: {exc.msg} at line {exc.lineno}, "
                                 f"column {exc.colno}") from exc


def _json_ring(coords: Any, where: str, what: str, *, lat_first: bool, item: str
               ) -> tuple[LatLon, ...]:
    """Read one ring of a JSON field file.

    GeoJSON positions are [lon, lat], QGroundControl plan points [lat, lon] (``lat_first``);
    ``item`` is what errors call one ("position" / "point").
    """
    pair = "[lat, lon]" if lat_first else "[lon, lat]"
    if not isinstance(coords, list):
        raise FieldFileError(where, f"{what} must be a list of {pair} {item}s")
    pts = []
    for k, c in enumerate(coords):
        if not isinstance(c, list) or len(c) < 2:
            raise FieldFileError(where, f"{what} {item} {k} must be {pair} (got {c!r})")
        lat, lon = (c[0], c[1]) if lat_first else (c[1], c[0])
        pts.append(_lat_lon(lat, lon, where, f"{what} {item} {k}"))
    return _open_ring(pts, where, what)


def _geojson_ring(coords: Any, where: str, what: str) -> tuple[LatLon, ...]:
    return _json_ring(coords, where, what, lat_first=False, item="position")


def _geojson_polygon(coords: Any, where: str) -> tuple[tuple[LatLon, ...], tuple]:
    if not isinstance(coords, list) or not coords:
        raise FieldFileError(where, "Polygon coordinates must be a list of rings")
    outer = _geojson_ring(coords[0], where, "outer ring")
    holes = tuple(_geojson_ring(r, where, f"hole {k}") for k, r in enumerate(coords[1:], 1))
    return outer, holes


def _feature_name(feat: dict) -> str | None:
    props = feat.get("properties") or {}
    for key in ("name", "id"):
        v = props.get(key) if isinstance(props, dict) else None
        if isinstance(v, (str, int)) and not isinstance(v, bool):
            return str(v)
    fid = feat.get("id")
    return str(fid) if isinstance(fid, (str, int)) and not isinstance(fid, bool) else None


def _read_geojson(p: Path) -> FieldFile:
    doc = _read_json(p)
    if not isinstance(doc, dict) or "type" not in doc:
        raise FieldFileError("", "not a GeoJSON object (no \"type\")")
    if doc["type"] == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list):
            raise FieldFileError("", "FeatureCollection without a \"features\" list")
    elif doc["type"] == "Feature":
        feats = [doc]
    else:                                      # a bare geometry
        feats = [{"type": "Feature", "geometry": doc, "properties": {}}]
    polygons, points = [], []
    for i, feat in enumerate(feats):
        if not isinstance(feat, dict) or feat.get("type") != "Feature":
            raise FieldFileError(_where("feature", i, None), "not a GeoJSON Feature")
        name = _feature_name(feat)
        where = _where("feature", i, name)
        geom = feat.get("geometry")
        if not isinstance(geom, dict):
            raise FieldFileError(where, "has no geometry")
        gtype = geom.get("type")
        coords = geom.get("coordinates")
        if gtype == "Polygon":
            outer, holes = _geojson_polygon(coords, where)
            polygons.append(GeoPolygon(where, name, i, outer, holes))
        elif gtype == "MultiPolygon":
            if not isinstance(coords, list) or len(coords) != 1:
                n = len(coords) if isinstance(coords, list) else 0
                raise FieldFileError(where, f"MultiPolygon with {n} parts: a mission flies one "
                                            "field polygon; give each part its own Feature "
                                            "and choose one with field.boundary.feature")
            outer, holes = _geojson_polygon(coords[0], where)
            polygons.append(GeoPolygon(where, name, i, outer, holes))
        elif gtype == "Point":
            if not isinstance(coords, list) or len(coords) < 2:
                raise FieldFileError(where, "Point coordinates must be [lon, lat]")
            ll = _lat_lon(coords[1], coords[0], where, "Point")
            points.append(_point_from_props(feat.get("properties") or {}, where, name, i, ll))
        else:
            raise FieldFileError(where, f"geometry type {gtype!r} is not a field: use Polygon "
                                        "or MultiPolygon for the field (holes as its inner "
                                        "rings) and Point with a radius_m property for "
                                        "obstacles")
    return FieldFile(p, "geojson", tuple(polygons), tuple(points))


def _point_from_props(props: Any, where: str, name: str | None, index: int,
                      ll: LatLon) -> GeoPoint:
    if not isinstance(props, dict):
        props = {}
    if "radius_m" not in props and "radius" not in props:
        raise FieldFileError(where, "a Point is an obstacle and needs a radius_m property "
                                    "(metres)")
    radius = _positive(props.get("radius_m", props.get("radius")), where, "radius_m")
    height = props.get("height_m")
    infl = props.get("influence_distance_m")
    return GeoPoint(where, name, index, ll, radius,
                    None if height is None else _positive(height, where, "height_m"),
                    None if infl is None else _positive(infl, where, "influence_distance_m"))


# ------------------------------------------------------------------------------- KML
def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if _local(c.tag) == name]


def _descendants(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el.iter() if _local(c.tag) == name]


def _kml_coords(el: ET.Element | None, where: str, what: str) -> list[LatLon]:
    text = el.text if el is not None else None
    if text is None or not text.strip():
        raise FieldFileError(where, f"{what} has no <coordinates>")
    pts = []
    for k, tup in enumerate(text.split()):
        parts = tup.split(",")
        try:
            lon, lat = float(parts[0]), float(parts[1])
        except (ValueError, IndexError):
            raise FieldFileError(where, f"{what} coordinate {k} must be lon,lat[,alt] "
                                        f"(got {tup!r})") from None
        pts.append(_lat_lon(lat, lon, where, f"{what} coordinate {k}"))
    return pts


def _kml_ring(boundary: ET.Element, where: str, what: str) -> tuple[LatLon, ...]:
    rings = _descendants(boundary, "LinearRing")
    coords = _descendants(rings[0], "coordinates") if rings else []
    return _open_ring(_kml_coords(coords[0] if coords else None, where, what), where, what)


def _kml_polygon(poly: ET.Element, where: str) -> tuple[tuple[LatLon, ...], tuple]:
    outer_b = _children(poly, "outerBoundaryIs")
    if not outer_b:
        raise FieldFileError(where, "Polygon without <outerBoundaryIs>")
    outer = _kml_ring(outer_b[0], where, "outer ring")
    holes = tuple(_kml_ring(b, where, f"hole {k}")
                  for k, b in enumerate(_children(poly, "innerBoundaryIs"), 1))
    return outer, holes


def _kml_data(pm: ET.Element) -> dict[str, str]:
    out: dict[str, str] = {}
    for d in _descendants(pm, "Data"):
        vals = _children(d, "value")
        name, value = d.get("name"), vals[0].text if vals else None
        if name and value:
            out[name] = value.strip()
    for d in _descendants(pm, "SimpleData"):
        name = d.get("name")
        if name and d.text:
            out[name] = d.text.strip()
    return out


_KML_GEOMETRIES = ("Polygon", "MultiGeometry", "Point", "LineString", "LinearRing", "Model",
                   "Track", "MultiTrack")


def _read_kml(p: Path) -> FieldFile:
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise FieldFileError("", f"invalid KML (XML): {exc}") from exc
    polygons, points = [], []
    for i, pm in enumerate(_descendants(root, "Placemark")):
        names = _children(pm, "name")
        name = (names[0].text or "").strip() or None if names else None
        where = _where("placemark", i, name)
        geoms = [c for c in pm if _local(c.tag) in _KML_GEOMETRIES]
        if not geoms:
            raise FieldFileError(where, "has no geometry")
        g = geoms[0]
        kind = _local(g.tag)
        if kind == "MultiGeometry":
            parts = [c for c in g if _local(c.tag) in _KML_GEOMETRIES]
            if len(parts) != 1 or _local(parts[0].tag) != "Polygon":
                raise FieldFileError(where, f"MultiGeometry of {len(parts)} parts: a mission "
                                            "flies one field polygon; give each part its own "
                                            "Placemark")
            g, kind = parts[0], "Polygon"
        if kind == "Polygon":
            outer, holes = _kml_polygon(g, where)
            polygons.append(GeoPolygon(where, name, i, outer, holes))
        elif kind == "Point":
            coords = _descendants(g, "coordinates")
            pts = _kml_coords(coords[0] if coords else None, where, "Point")
            data = _kml_data(pm)
            props: dict[str, Any] = {}
            for key in ("radius_m", "height_m", "influence_distance_m"):
                if key in data:
                    try:
                        props[key] = float(data[key])
                    except ValueError:
                        raise FieldFileError(where, f"{key} must be a number "
                                                    f"(got {data[key]!r})") from None
            points.append(_point_from_props(props, where, name, i, pts[0]))
        else:
            raise FieldFileError(where, f"geometry <{kind}> is not a field: use <Polygon> for "
                                        "the field (holes as <innerBoundaryIs>) and <Point> "
                                        "with a radius_m <Data> for obstacles")
    return FieldFile(p, "kml", tuple(polygons), tuple(points))


# ------------------------------------------------------------------------------- QGC .plan
def _qgc_ring(poly: Any, where: str, what: str) -> tuple[LatLon, ...]:
    return _json_ring(poly, where, what, lat_first=True, item="point")


def _read_qgc_plan(p: Path) -> FieldFile:
    doc = _read_json(p)
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise FieldFileError("", "not a QGroundControl plan (fileType is not \"Plan\")")
    polygons: list[GeoPolygon] = []
    holes: list[tuple[tuple[LatLon, ...], str]] = []
    points: list[GeoPoint] = []
    index = 0
    items = (doc.get("mission") or {}).get("items") or []
    for k, item in enumerate(items if isinstance(items, list) else []):
        if isinstance(item, dict) and item.get("type") == "ComplexItem" and \
                str(item.get("complexItemType", "")).lower() == "survey":
            where = _where("survey item", k, None)
            polygons.append(GeoPolygon(where, f"survey {k}", index,
                                       _qgc_ring(item.get("polygon"), where, "polygon")))
            index += 1
    fence = doc.get("geoFence") or {}
    for k, fp in enumerate(fence.get("polygons") or []):
        where = _where("geofence polygon", k, None)
        if not isinstance(fp, dict):
            raise FieldFileError(where, "must be an object")
        ring = _qgc_ring(fp.get("polygon"), where, "polygon")
        if fp.get("inclusion", True):
            polygons.append(GeoPolygon(where, f"fence {k}", index, ring))
            index += 1
        else:
            holes.append((ring, where))
    for k, fc in enumerate(fence.get("circles") or []):
        where = _where("geofence circle", k, None)
        circle = fc.get("circle") if isinstance(fc, dict) else None
        if not isinstance(circle, dict) or not isinstance(circle.get("center"), list):
            raise FieldFileError(where, "must have circle.center [lat, lon] and circle.radius")
        c = circle["center"]
        if len(c) < 2:
            raise FieldFileError(where, "circle.center must be [lat, lon]")
        ll = _lat_lon(c[0], c[1], where, "circle center")
        radius = _positive(circle.get("radius"), where, "circle.radius")
        if fc.get("inclusion", False):
            raise FieldFileError(where, "an inclusion circle is not a field; draw the field as "
                                        "a survey or inclusion polygon")
        points.append(GeoPoint(where, f"circle{k}", k, ll, radius))
    # a plan whose survey polygon is the field: its inclusion fence is only the fence
    if any((pg.name or "").startswith("survey") for pg in polygons):
        polygons = [pg for pg in polygons if (pg.name or "").startswith("survey")]
    return FieldFile(p, "qgc_plan", tuple(polygons), tuple(points), tuple(holes))
