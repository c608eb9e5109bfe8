"""Mission sections of the ground: ``field`` and ``obstacles``.

``field`` is an inline ENU polygon or a WGS-84 field file, with its geodetic origin;
``obstacles`` are merged with the trees of the field file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from companion.errors import MissionError
from companion.mission import geometry
from companion.mission.convert import (
    ANY,
    Section,
    _kind,
    as_list,
    fail,
    num,
    optional,
    text,
    vector,
)
from companion.mission.schema import (
    Field,
    FieldSource,
    GeodeticOrigin,
    Obstacle,
)

_SITL_HOME = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}


def _ring(value: Any, path: str) -> tuple:
    pts_raw = as_list(value, path, min_len=3)
    return tuple(vector(2, ANY)(p, f"{path}[{i}]") for i, p in enumerate(pts_raw))


def read_origin(s: Section) -> GeodeticOrigin:
    """Read ``field.geodetic_origin`` [deg, deg, m AMSL]; absent: PX4 SITL's default home."""
    if s.has("geodetic_origin"):
        g = Section(s.data["geodetic_origin"], s.sub("geodetic_origin"))
        origin = GeodeticOrigin(
            lat_deg=g.get("lat_deg", num(ge=-90.0, le=90.0)),
            lon_deg=g.get("lon_deg", num(ge=-180.0, le=180.0)),
            alt_amsl_m=g.get("alt_amsl_m", num(ge=-500.0, le=9000.0)),
        )
        g.close()
        return origin
    return GeodeticOrigin(**_SITL_HOME)


def _feature_selector(value: Any, path: str):
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise fail(path, f"must be a feature name (string) or index (integer), not "
                          f"{_kind(value)}", value)
    if isinstance(value, int) and value < 0:
        raise fail(path, "must be >= 0", value)
    return value


def _import_boundary(value: Any, path: str, origin: GeodeticOrigin, base_dir: Path):
    """Import ``field.boundary``: a file name, or {file, feature, obstacle_height_m, ...}.

    The mapping form also takes obstacle_influence_distance_m.  Returns the FieldImport, its
    point obstacles given those defaults where the file has no height / influence of their own.
    """
    from companion.fields.import_field import FieldImportError, import_field

    spec = {"file": value} if isinstance(value, str) else value
    b = Section(spec, path, what="a file name or a mapping {file, feature, ...}")
    fname = b.get("file", text())
    feature = b.get("feature", optional(_feature_selector), None)
    height = b.get("obstacle_height_m", num(gt=0.0, le=500.0), 5.0)
    infl = b.get("obstacle_influence_distance_m", num(gt=0.0, le=100.0), 1.5)
    b.close()
    file_path = Path(fname) if Path(fname).is_absolute() else base_dir / fname
    try:
        return import_field(file_path, origin, feature=feature, display_path=fname,
                            obstacle_height_m=height, obstacle_influence_distance_m=infl)
    except FieldImportError as exc:
        raise MissionError(path, str(exc)) from None


def read_field(value: Any, path: str, base_dir: Path) -> tuple[Field, tuple[Obstacle, ...]]:
    """Read the field section; also return the obstacles that came with a boundary file."""
    s = Section(value, path)
    origin = read_origin(s)
    has_file, has_enu = s.has("boundary"), s.has("boundary_enu_m")
    if has_file and has_enu:
        raise MissionError(s.sub("boundary"), "give either boundary (a GeoJSON, KML or "
                                              "QGroundControl .plan file) or boundary_enu_m, "
                                              "not both")
    if not has_file and not has_enu:
        raise MissionError(s.sub("boundary_enu_m"), "required key is missing (or give "
                                                    "boundary: a field file)")
    bpath = s.sub("boundary" if has_file else "boundary_enu_m")
    source = None
    file_obstacles: tuple[Obstacle, ...] = ()
    if has_file:
        imp = _import_boundary(s.data["boundary"], bpath, origin, base_dir)
        pts, holes = imp.boundary_enu_m, list(imp.holes_enu_m)
        err = imp.error
        source = FieldSource(file=imp.file, format=imp.format, feature=imp.feature,
                             boundary_lat_lon_deg=imp.boundary_lat_lon_deg,
                             holes_lat_lon_deg=imp.holes_lat_lon_deg,
                             conversion_error_m=err.horizontal_m, ground_drop_m=err.vertical_m,
                             flight_frame_difference_m=err.flight_frame_m)
        file_obstacles = imp.obstacles
    else:
        pts = _ring(s.data["boundary_enu_m"], bpath)
        holes = []
    hpath = s.sub("holes_enu_m")
    for k, h in enumerate(as_list(s.get("holes_enu_m", lambda v, _p: v, []), hpath)):
        holes.append(_ring(h, f"{hpath}[{k}]"))
    working = s.get("working_height_m", num(gt=0.0, le=100.0))
    swath = s.get("swath_width_m", num(gt=0.0, le=50.0))
    overlap = s.get("lane_overlap_m", num(ge=0.0), 0.0)
    clearance = s.get("hole_clearance_m", num(ge=0.0, le=10.0), 0.3)
    if overlap >= swath:
        raise fail(s.sub("lane_overlap_m"),
                   f"must be smaller than field.swath_width_m ({swath:g})", overlap)
    s.close()
    problem = geometry.polygon_problem(pts)
    if problem is not None:
        raise MissionError(bpath, problem)
    if holes:
        from companion.fields.import_field import holes_problem

        problem = holes_problem(pts, holes)
        if problem is not None:
            where = f"{source.file} {source.feature}: " if source is not None else ""
            raise MissionError(hpath if source is None else bpath, where + problem)
    fld = Field(boundary_enu_m=pts, working_height_m=working, swath_width_m=swath,
                lane_overlap_m=overlap, geodetic_origin=origin,
                holes_enu_m=tuple(tuple(h) for h in holes), hole_clearance_m=clearance,
                source=source)
    return fld, file_obstacles


def read_obstacles(value: Any, path: str) -> tuple[Obstacle, ...]:
    """Read the ``obstacles`` list at ``path`` (cylinders in mission ENU [m]; ids unique)."""
    items = as_list([] if value is None else value, path)
    out: list[Obstacle] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(items):
        p = f"{path}[{i}]"
        s = Section(item, p)
        oid = s.get("id", text(ident=True))
        if oid in seen:
            raise fail(s.sub("id"), f"duplicate obstacle id, already used by {path}[{seen[oid]}]",
                       oid)
        seen[oid] = i
        out.append(Obstacle(
            id=oid,
            center_enu_m=s.get("center_enu_m", vector(2, ANY)),
            radius_m=s.get("radius_m", num(gt=0.0, le=100.0)),
            height_m=s.get("height_m", num(gt=0.0, le=500.0)),
            influence_distance_m=s.get("influence_distance_m", num(gt=0.0, le=100.0)),
        ))
        s.close()
    return tuple(out)


def merge_file_obstacles(obstacles: tuple[Obstacle, ...],
                         from_file: tuple[Obstacle, ...]) -> tuple[Obstacle, ...]:
    """Return the mission's obstacles followed by the boundary file's points (ids must differ)."""
    ids = {o.id for o in obstacles}
    for o in from_file:
        if o.id in ids:
            raise MissionError("field.boundary", f"the field file's obstacle {o.id!r} has the id "
                                                 "of an obstacle in obstacles; rename one")
        ids.add(o.id)
    return obstacles + from_file
