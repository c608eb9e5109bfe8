"""A field file -> the mission's field: outer ring, holes and point obstacles in mission ENU.

:func:`import_field` picks the field feature (the only polygon, or the one named by
``feature``), converts it with pymap3d (``companion.fields.geodesy``), checks it (simple
rings, holes inside the field and apart from each other, every vertex near the mission
origin) and reports the conversion error bound.  Every error is a ``FieldImportError``
whose message starts with the file and the feature.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from companion.fields import geodesy
from companion.fields.readers import FieldFileError, GeoPolygon, read_field_file
from companion.mission.geometry import polygon_problem, signed_area
from companion.obstacle import Obstacle

__all__ = ["FieldImportError", "FieldImport", "import_field",
           "MAX_DISTANCE_FROM_ORIGIN_M", "ring_problem", "holes_problem"]

#: Vertices further than this from ``field.geodetic_origin`` are refused: the mission frame is
#: a tangent plane, and a far-away field usually means swapped coordinates or a wrong origin.
MAX_DISTANCE_FROM_ORIGIN_M = 10_000.0

Ring = tuple[tuple[float, float], ...]


class FieldImportError(ValueError):
    """A field file that does not give a usable field (the message names file and feature)."""


@dataclass(frozen=True, slots=True)
class FieldImport:
    """The field of a file in mission ENU, and where it came from."""

    file: str
    format: str
    feature: str                     # "feature 0 ('north plot')"
    boundary_enu_m: Ring             # counter-clockwise, open
    holes_enu_m: tuple[Ring, ...]    # clockwise, open
    boundary_lat_lon_deg: Ring
    holes_lat_lon_deg: tuple[Ring, ...]
    obstacles: tuple[Obstacle, ...]  # the file's points, with the defaults where they had none
    error: geodesy.ConversionError


def ring_problem(ring, what: str) -> str | None:
    """Why ``ring`` (K, 2) is not a simple polygon (``polygon_problem``), prefixed by ``what``."""
    problem = polygon_problem([tuple(p) for p in ring])
    return None if problem is None else f"{what}: {problem} (mission ENU metres)"


def holes_problem(outer, holes) -> str | None:
    """Why the hole rings do not lie inside ``outer`` and apart from each other, or None."""
    field_poly = shapely.Polygon(outer)
    polys: list[shapely.Polygon] = []
    for k, h in enumerate(holes, 1):
        problem = ring_problem(h, f"hole {k}")
        if problem:
            return problem
        hp = shapely.Polygon(h)
        if not field_poly.contains(hp):
            out = hp.difference(field_poly).area
            if out >= hp.area - 1e-9:
                return f"hole {k} lies outside the field"
            return (f"hole {k} crosses the field boundary ({out:.2f} m^2 of it outside the "
                    "field); a hole must lie inside the field (cut the field boundary instead)")
        for j, other in enumerate(polys, 1):
            if hp.intersects(other):
                return f"holes {j} and {k} overlap or touch; merge them into one hole"
        polys.append(hp)
    return None


def _ident(name: str | None, fallback: str) -> str:
    if not name:
        return fallback
    s = re.sub(r"[^A-Za-z0-9_\-]", "_", name.strip())
    if not s or not s[0].isalpha():
        s = "o" + s
    return s[:32]


def _select(polys: tuple[GeoPolygon, ...], feature, where_file: str) -> GeoPolygon:
    if not polys:
        raise FieldImportError(f"{where_file}: no field polygon in the file (a GeoJSON Polygon "
                               "or MultiPolygon feature, a KML Polygon placemark, or a QGC "
                               "survey / inclusion-geofence polygon)")
    listing = ", ".join(p.where for p in polys)
    if feature is None:
        if len(polys) > 1:
            raise FieldImportError(f"{where_file}: {len(polys)} polygons ({listing}); choose "
                                   "the field with field.boundary.feature (its name or index)")
        return polys[0]
    for p in polys:
        if isinstance(feature, int) and not isinstance(feature, bool):
            if p.index == feature:
                return p
        elif p.name == str(feature):
            return p
    raise FieldImportError(f"{where_file}: no polygon feature {feature!r} (polygons: {listing})")


def _check_near_origin(lat_lon, origin, where: str) -> None:
    for k, (lat, lon) in enumerate(lat_lon):
        d = geodesy.distance_from_origin_m(lat, lon, origin)
        if d > MAX_DISTANCE_FROM_ORIGIN_M:
            raise FieldImportError(
                f"{where}: vertex {k} ({lat:.6f}, {lon:.6f}) is {d / 1000.0:.1f} km from "
                f"field.geodetic_origin ({origin.lat_deg:.6f}, {origin.lon_deg:.6f}); set the "
                f"origin near the field (at most {MAX_DISTANCE_FROM_ORIGIN_M / 1000:g} km away)"
                " -- or are latitude and longitude swapped?")


def _ccw(ring: np.ndarray, ccw: bool) -> np.ndarray:
    is_ccw = signed_area(ring.tolist()) > 0.0
    return ring if is_ccw == ccw else ring[::-1].copy()


def import_field(path: str | Path, origin, *, feature=None, display_path: str | None = None,
                 obstacle_height_m: float = math.inf,
                 obstacle_influence_distance_m: float = 0.0
                 ) -> FieldImport:
    """Read ``path`` and convert the selected field polygon to mission ENU.

    ``origin``: GeodeticOrigin of the mission; ``feature``: name (str) or index (int) of the
    field polygon when the file has several; ``display_path``: how errors name the file;
    ``obstacle_height_m`` / ``obstacle_influence_distance_m``: given to the file's point
    obstacles that carry no height / influence distance of their own (the mission's
    ``field.boundary`` defaults; unset: unknown height, no APF influence).
    """
    shown = display_path or str(path)
    try:
        ff = read_field_file(path)
    except FieldFileError as exc:
        raise FieldImportError(f"{shown} {exc}" if exc.where else f"{shown}: {exc}") from exc
    except OSError as exc:
        raise FieldImportError(f"{shown}: cannot read field file: {exc.strerror or exc}") \
            from exc
    poly = _select(ff.polygons, feature, shown)
    where = f"{shown} {poly.where}"
    rings_ll = [poly.outer] + list(poly.holes) + [r for r, _w in ff.extra_holes]
    for ring in rings_ll:
        _check_near_origin(ring, origin, where)
    outer_enu = _ccw(geodesy.wgs84_to_enu([p[0] for p in poly.outer],
                                          [p[1] for p in poly.outer], origin), True)
    problem = ring_problem(outer_enu, "outer ring")
    if problem:
        raise FieldImportError(f"{where}: {problem}")
    holes_enu = [_ccw(geodesy.wgs84_to_enu([p[0] for p in h], [p[1] for p in h], origin),
                      False) for h in rings_ll[1:]]
    problem = holes_problem(outer_enu, holes_enu)
    if problem:
        raise FieldImportError(f"{where}: {problem}")
    all_ll = np.array([p for ring in rings_ll for p in ring])
    all_xy = np.vstack([geodesy.wgs84_to_enu(all_ll[:, 0], all_ll[:, 1], origin)])
    err = geodesy.conversion_error(all_ll[:, 0], all_ll[:, 1], all_xy, origin)
    obstacles, seen = [], set()
    for k, pt in enumerate(ff.points):
        pwhere = f"{shown} {pt.where}"
        _check_near_origin([pt.lat_lon], origin, pwhere)
        xy = geodesy.wgs84_to_enu([pt.lat_lon[0]], [pt.lat_lon[1]], origin)[0]
        oid = _ident(pt.name, f"{_ident(Path(shown).stem, 'field')[:24]}_pt{k}")
        if oid in seen:
            raise FieldImportError(f"{pwhere}: obstacle id {oid!r} is used by another point of "
                                   "the file; give the points distinct names")
        seen.add(oid)
        obstacles.append(Obstacle(
            center_enu_m=(float(xy[0]), float(xy[1])), radius_m=pt.radius_m,
            height_m=pt.height_m if pt.height_m is not None else obstacle_height_m,
            influence_distance_m=(pt.influence_distance_m if pt.influence_distance_m
                                  is not None else obstacle_influence_distance_m),
            id=oid))
    return FieldImport(
        file=shown, format=ff.format, feature=poly.where,
        boundary_enu_m=tuple((float(x), float(y)) for x, y in outer_enu),
        holes_enu_m=tuple(tuple((float(x), float(y)) for x, y in h) for h in holes_enu),
        boundary_lat_lon_deg=poly.outer, holes_lat_lon_deg=tuple(rings_ll[1:]),
        obstacles=tuple(obstacles), error=err)


def field_area_m2(outer, holes=()) -> float:
    """Area of the field minus its holes [m^2]."""
    return float(shapely.Polygon(outer, list(holes)).area)


def widest_inscribed_circle_m(outer, holes=()) -> float:
    """Diameter of the largest circle inside the field and outside its holes [m]."""
    poly = shapely.Polygon(outer, list(holes))
    tol = max(0.01, math.sqrt(poly.area) * 1e-4)
    line = shapely.maximum_inscribed_circle(poly, tolerance=tol)
    return 2.0 * float(line.length)
