"""Strict loader: mission YAML (or dict) -> :class:`~companion.mission.schema.Mission`.

Rules: unknown keys are rejected at every level, types are checked (a bool is
not a number; an int is accepted where a float is expected; NaN/inf are rejected), bounds
are checked, and every failure is a :class:`~companion.errors.MissionError` whose message
starts with the YAML key path: ``"vehicle_model.mass_kg: must be > 0 (got -1.6)"``.
Cross-checks (graph reachability, separations, obstacle placement, boundary simplicity)
run after each section has been read, so the first error reported is the most local one.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

from companion.errors import MissionError
from companion.mission import geometry
from companion.mission.schema import (
    ADAPTIVE_MODES,
    INNER_LOOPS,
    LAWS,
    LINK_LOSS_ACTIONS,
    ROLES,
    SCHEMA_VERSION,
    SIG_MODES,
    SIGN_MODES,
    SPRAY_COMMAND_KEYS,
    SPRAY_COMMANDS,
    WIND_MODEL_KEYS,
    WIND_MODELS,
    AutopilotConfig,
    ControlConfig,
    Field,
    FieldSource,
    Formation,
    FormationOffset,
    GeodeticOrigin,
    GraphEdge,
    GuidanceConfig,
    MavlinkEndpoint,
    Mission,
    Obstacle,
    SafetyConfig,
    SimConfig,
    SlidingModeGains,
    SprayConfig,
    TimingConfig,
    TransportConfig,
    VehicleModel,
    VehicleSpec,
    WindConfig,
)

__all__ = ["load_mission", "mission_from_dict", "vehicle_model_defaults"]

_REQUIRED = object()
Conv = Callable[[Any, str], Any]


# --------------------------------------------------------------------------- formatting
def _fmt(value: Any) -> str:
    """A value as it would look in YAML (for the ``(got X)`` part of messages)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        out = f"{value:g}"
        return out if any(c in out for c in ".e") else out + ".0"   # 1.0 stays a float
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items())
        return "{" + (items if len(items) < 80 else items[:77] + "...") + "}"
    return repr(value)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return type(value).__name__


def _fail(path: str, problem: str, got: Any = _REQUIRED) -> MissionError:
    if got is not _REQUIRED:
        problem = f"{problem} (got {_fmt(got)})"
    return MissionError(path, problem)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


# --------------------------------------------------------------------------- converters
def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(path, f"must be a number, not {_kind(value)}", value)
    v = float(value)
    if not math.isfinite(v):
        raise _fail(path, "must be a finite number", value)
    return v


def num(*, gt: float | None = None, ge: float | None = None,
        lt: float | None = None, le: float | None = None) -> Conv:
    """Float converter with optional bounds (ints accepted, bools refused)."""

    def conv(value: Any, path: str) -> float:
        v = _number(value, path)
        if gt is not None and not v > gt:
            raise _fail(path, f"must be > {gt:g}", value)
        if ge is not None and not v >= ge:
            raise _fail(path, f"must be >= {ge:g}", value)
        if lt is not None and not v < lt:
            raise _fail(path, f"must be < {lt:g}", value)
        if le is not None and not v <= le:
            raise _fail(path, f"must be <= {le:g}", value)
        return v

    return conv


def integer(*, ge: int | None = None, le: int | None = None) -> Conv:
    def conv(value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(path, f"must be an integer, not {_kind(value)}", value)
        if ge is not None and value < ge:
            raise _fail(path, f"must be >= {ge}", value)
        if le is not None and value > le:
            raise _fail(path, f"must be <= {le}", value)
        return int(value)

    return conv


def boolean(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise _fail(path, f"must be true or false, not {_kind(value)}", value)
    return value


_ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]{0,31}$")


def text(*, ident: bool = False, allow_empty: bool = False) -> Conv:
    def conv(value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise _fail(path, f"must be a string, not {_kind(value)}", value)
        if not allow_empty and not value.strip():
            raise _fail(path, "must not be empty", value)
        if ident and not _ID_RE.match(value):
            raise _fail(path, "must be an identifier: a letter, then letters, digits, '_' or '-'"
                              " (at most 32 characters)", value)
        return value

    return conv


def choice(options: tuple[str, ...]) -> Conv:
    def conv(value: Any, path: str) -> str:
        if not isinstance(value, str) or value not in options:
            raise _fail(path, "must be one of " + ", ".join(options), value)
        return value

    return conv


def optional(inner: Conv) -> Conv:
    def conv(value: Any, path: str) -> Any:
        return None if value is None else inner(value, path)

    return conv


def vector(n: int, elem: Conv) -> Conv:
    """A list of exactly ``n`` elements -> tuple."""

    def conv(value: Any, path: str) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise _fail(path, f"must be a list of {n} numbers, not {_kind(value)}", value)
        if len(value) != n:
            raise _fail(path, f"must have exactly {n} elements, not {len(value)}", value)
        return tuple(elem(v, f"{path}[{i}]") for i, v in enumerate(value))

    return conv


def per_axis(elem: Conv) -> Conv:
    """A scalar (same value on all three axes) or a 3-list -> 3-tuple."""
    vec = vector(3, elem)

    def conv(value: Any, path: str) -> tuple:
        if isinstance(value, (list, tuple)):
            return vec(value, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _fail(path, f"must be a number or a list of 3 numbers, not {_kind(value)}", value)
        v = elem(value, path)
        return (v, v, v)

    return conv


# --------------------------------------------------------------------------- mapping reader
class _Section:
    """Reads one YAML mapping, remembering which keys were consumed.

    ``close()`` rejects every key that no ``get`` asked for, with a did-you-mean hint.
    """

    def __init__(self, value: Any, path: str, *, what: str = "a mapping") -> None:
        if not isinstance(value, Mapping):
            raise _fail(path or "(document)", f"must be {what}, not {_kind(value)}", value)
        for k in value:
            if not isinstance(k, str):
                raise _fail(_join(path, str(k)), f"keys must be strings, not {_kind(k)}", k)
        self.data = value
        self.path = path
        self.known: list[str] = []

    def sub(self, key: str) -> str:
        return _join(self.path, key)

    def has(self, key: str) -> bool:
        if key not in self.known:
            self.known.append(key)
        return key in self.data

    def get(self, key: str, conv: Conv, default: Any = _REQUIRED) -> Any:
        if key not in self.known:
            self.known.append(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise _fail(self.sub(key), "required key is missing")
            return default
        return conv(self.data[key], self.sub(key))

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        return self.get(key, lambda v, _p: v, default)

    def close(self, allowed_note: str = "") -> None:
        for k in self.data:
            if k not in self.known:
                hint = difflib.get_close_matches(k, self.known, n=1)
                did = f"; did you mean '{hint[0]}'?" if hint else ""
                raise MissionError(
                    self.sub(k),
                    f"unknown key{allowed_note}{did} (allowed: {', '.join(self.known)})")


def _list(value: Any, path: str, *, min_len: int = 0) -> list:
    if not isinstance(value, (list, tuple)):
        raise _fail(path, f"must be a list, not {_kind(value)}", value)
    if len(value) < min_len:
        raise _fail(path, f"must have at least {min_len} element{'s' if min_len > 1 else ''}",
                    value)
    return list(value)


# --------------------------------------------------------------------------- YAML
class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys and reads ``1e-3`` as a float (YAML 1.2)."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    out: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in out:
            m = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", m)
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _parse_yaml(text_: str, source: str) -> Any:
    try:
        return yaml.load(text_, Loader=_StrictLoader)  # noqa: S506 - safe loader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source} line {mark.line + 1}, column {mark.column + 1}" if mark else source
        what = exc.problem or str(exc)
        ctx = f" ({exc.context})" if exc.context else ""
        raise MissionError("", f"{where}: invalid YAML: {what}{ctx}") from exc
    except yaml.YAMLError as exc:  # pragma: no cover - non-marked errors are rare
        raise MissionError("", f"{source}: invalid YAML: {exc}") from exc


# --------------------------------------------------------------------------- defaults
# Fallback F450 parameters, used only when flightcore.vehicle cannot supply them.
# Paper values: mass, inertia, arm length, gravity; max thrust per motor: docs/notes/dynamics.md.
_VEHICLE_MODEL_FALLBACK: dict[str, Any] = {
    "mass_kg": 1.6,
    "inertia_kg_m2": (0.0232, 0.0249, 0.0342),
    "arm_length_m": 0.2,
    "gravity_m_s2": 9.8,
    "drag_trans_n_s_m": (0.25, 0.25, 0.25),
    "drag_rot_n_m_s2": (3.0e-3, 3.0e-3, 5.0e-3),
    "rotor_inertia_kg_m2": 5.0e-5,
    "thrust_coeff_n_s2": 1.42e-5,
    "yaw_moment_coeff_m": 0.016,
    "max_thrust_per_motor_n": 8.0,
    "motor_time_constant_s": 0.03,
}
_VEC3_PARAMS = ("inertia_kg_m2", "drag_trans_n_s_m", "drag_rot_n_m_s2")
_MAY_BE_ZERO = ("drag_trans_n_s_m", "drag_rot_n_m_s2", "rotor_inertia_kg_m2")


def vehicle_model_defaults() -> dict[str, Any]:
    """Default airframe parameters: the field defaults of
    ``sim_bridge.dynamics.params.QuadrotorParams`` where it defines them, else the fallback."""
    out = dict(_VEHICLE_MODEL_FALLBACK)
    try:
        import dataclasses

        from flightcore import vehicle as _params
    except ImportError:
        return out
    cls = getattr(_params, "QuadrotorParams", None)
    if cls is None or not dataclasses.is_dataclass(cls):
        return out
    for f in dataclasses.fields(cls):
        if f.name not in out:
            continue
        if f.default is not dataclasses.MISSING:
            val = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            val = f.default_factory()  # type: ignore[misc]
        else:
            continue
        out[f.name] = tuple(float(x) for x in val) if f.name in _VEC3_PARAMS else float(val)
    return out


# Table I gains; lambda and the non-paper values are those of PositionSmcParams and
# InnerLoopConfig (docs/notes/formation.md, docs/notes/dynamics.md, docs/notes/mission.md).
_POSITION_DEFAULTS: dict[str, Any] = {
    "c1": 1.0, "c2": 2.031, "c3": 0.051, "alpha": 0.25, "rho1": 1.2, "rho2": 3.0,
    "lambda": 0.5, "k1_init": 2.0, "k2_init": 0.5,
    "sig_mode": "smooth", "sig_eps": 0.02, "sign_mode": "tanh", "sign_eps": 0.02,
    "adaptive": "bounded", "leak_per_s": 0.05, "k1_max": 8.0, "k2_max": 5.0,
    "adapt_dead_zone_m_s": 0.0,
}
_ATTITUDE_DEFAULTS: dict[str, Any] = {
    "c1": 1.5, "c2": 12.0, "c3": 0.2, "alpha": 0.2, "rho1": 2.0, "rho2": 4.0,
    "lambda": 0.8, "k1_init": 15.0, "k2_init": 5.0,
    "sig_mode": "smooth", "sig_eps": 0.005, "sign_mode": "tanh", "sign_eps": 0.01,
    "adaptive": "bounded", "leak_per_s": 0.1, "k1_max": 40.0, "k2_max": 20.0,
}

_SITL_HOME = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}

_POS = num(gt=0.0)
_NONNEG = num(ge=0.0)
_ANY = num()


# --------------------------------------------------------------------------- sections
def _ring(value: Any, path: str) -> tuple:
    pts_raw = _list(value, path, min_len=3)
    return tuple(vector(2, _ANY)(p, f"{path}[{i}]") for i, p in enumerate(pts_raw))


def _read_origin(s: _Section) -> GeodeticOrigin:
    if s.has("geodetic_origin"):
        g = _Section(s.data["geodetic_origin"], s.sub("geodetic_origin"))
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
        raise _fail(path, f"must be a feature name (string) or index (integer), not "
                          f"{_kind(value)}", value)
    if isinstance(value, int) and value < 0:
        raise _fail(path, "must be >= 0", value)
    return value


def _import_boundary(value: Any, path: str, origin: GeodeticOrigin, base_dir: Path):
    """``field.boundary``: a file name, or {file, feature, obstacle_height_m,
    obstacle_influence_distance_m}; returns (FieldImport, height default, influence default)."""
    from companion.fields.import_field import FieldImportError, import_field

    spec = {"file": value} if isinstance(value, str) else value
    b = _Section(spec, path, what="a file name or a mapping {file, feature, ...}")
    fname = b.get("file", text())
    feature = b.get("feature", optional(_feature_selector), None)
    height = b.get("obstacle_height_m", num(gt=0.0, le=500.0), 5.0)
    infl = b.get("obstacle_influence_distance_m", num(gt=0.0, le=100.0), 1.5)
    b.close()
    file_path = Path(fname) if Path(fname).is_absolute() else base_dir / fname
    try:
        imp = import_field(file_path, origin, feature=feature, display_path=fname)
    except FieldImportError as exc:
        raise MissionError(path, str(exc)) from None
    return imp, height, infl


def _read_field(value: Any, path: str, base_dir: Path) -> tuple[Field, tuple[Obstacle, ...]]:
    """The field section; also the obstacles that came with a boundary file."""
    s = _Section(value, path)
    origin = _read_origin(s)
    has_file, has_enu = s.has("boundary"), s.has("boundary_enu_m")
    if has_file and has_enu:
        raise MissionError(s.sub("boundary"), "give either boundary (a GeoJSON, KML or "
                                              "QGroundControl .plan file) or boundary_enu_m, "
                                              "not both")
    if not has_file and not has_enu:
        raise MissionError(s.sub("boundary_enu_m"), "required key is missing (or give "
                                                    "boundary: a field file)")
    bpath = s.sub("boundary" if has_file else "boundary_enu_m")
    source, file_obstacles = None, ()
    if has_file:
        imp, height, infl = _import_boundary(s.data["boundary"], bpath, origin, base_dir)
        pts, holes = imp.boundary_enu_m, list(imp.holes_enu_m)
        err = imp.error
        source = FieldSource(file=imp.file, format=imp.format, feature=imp.feature,
                             boundary_lat_lon_deg=imp.boundary_lat_lon_deg,
                             holes_lat_lon_deg=imp.holes_lat_lon_deg,
                             conversion_error_m=err.horizontal_m, ground_drop_m=err.vertical_m,
                             flight_frame_difference_m=err.flight_frame_m)
        file_obstacles = tuple(Obstacle(
            id=o.id, center_enu_m=o.center_enu_m, radius_m=o.radius_m,
            height_m=o.height_m if o.height_m is not None else height,
            influence_distance_m=(o.influence_distance_m if o.influence_distance_m is not None
                                  else infl)) for o in imp.obstacles)
    else:
        pts = _ring(s.data["boundary_enu_m"], bpath)
        holes = []
    hpath = s.sub("holes_enu_m")
    for k, h in enumerate(_list(s.get("holes_enu_m", lambda v, _p: v, []), hpath)):
        holes.append(_ring(h, f"{hpath}[{k}]"))
    working = s.get("working_height_m", num(gt=0.0, le=100.0))
    swath = s.get("swath_width_m", num(gt=0.0, le=50.0))
    overlap = s.get("lane_overlap_m", num(ge=0.0), 0.0)
    clearance = s.get("hole_clearance_m", num(ge=0.0, le=10.0), 0.3)
    if overlap >= swath:
        raise _fail(s.sub("lane_overlap_m"),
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


def _read_vehicle_model(value: Any, path: str) -> VehicleModel:
    defaults = vehicle_model_defaults()
    s = _Section({} if value is None else value, path)
    vals = {}
    for key, dflt in defaults.items():
        # drag and rotor inertia may be 0 (the paper's drag-free, gyro-free model), as in
        # QuadrotorParams; everything else must be > 0
        elem = _NONNEG if key in _MAY_BE_ZERO else _POS
        conv = vector(3, elem) if key in _VEC3_PARAMS else elem
        vals[key] = s.get(key, conv, dflt)
    s.close()
    return VehicleModel(**vals)


def _read_vehicles(value: Any, path: str) -> tuple[VehicleSpec, ...]:
    items = _list(value, path, min_len=1)
    out: list[VehicleSpec] = []
    seen_ids: dict[str, int] = {}
    seen_sys: dict[int, int] = {}
    for i, item in enumerate(items):
        p = f"{path}[{i}]"
        s = _Section(item, p)
        vid = s.get("id", text(ident=True))
        if vid in seen_ids:
            raise _fail(s.sub("id"),
                        f"duplicate vehicle id, already used by {path}[{seen_ids[vid]}]", vid)
        seen_ids[vid] = i
        role = s.get("role", choice(ROLES))
        start = s.get("start_enu_m", vector(3, _ANY))
        if start[2] < 0.0:
            raise _fail(f"{s.sub('start_enu_m')}[2]", "must be >= 0 (on or above the ground)",
                        start[2])
        yaw = s.get("start_yaw_deg", num(gt=-360.0, le=360.0), 0.0)
        if s.has("mavlink"):
            m = _Section(s.data["mavlink"], s.sub("mavlink"))
            url = m.get("url", optional(_mavlink_url), None)
            sysid = m.get("system_id", integer(ge=1, le=255), i + 1)
            compid = m.get("component_id", integer(ge=1, le=255), 1)
            m.close()
            sys_path = m.sub("system_id")
        else:
            url, sysid, compid = None, i + 1, 1
            sys_path = s.sub("mavlink")
        if sysid in seen_sys:
            j = seen_sys[sysid]
            raise _fail(sys_path, f"duplicate MAVLink system id: {items[j].get('id', j)!s} "
                                  f"({path}[{j}]) already uses it", sysid)
        seen_sys[sysid] = i
        origin = s.get("origin_enu_m", optional(vector(3, _ANY)), None)
        s.close()
        out.append(VehicleSpec(
            id=vid, role=role, start_enu_m=start, start_yaw_deg=yaw,
            mavlink=MavlinkEndpoint(url=url, system_id=sysid, component_id=compid),
            origin_enu_m=start if origin is None else origin,
            origin_from_start=origin is None))
    leaders = [v.id for v in out if v.is_leader]
    if len(leaders) != 1:
        raise _fail(path, f"exactly one vehicle must have role: leader, found {len(leaders)}",
                    leaders)
    return tuple(out)


_URL_RE = re.compile(
    r"^(?:(?:udpin|udpout|udp|udpbcast|tcp|tcpin):[^:\s]+:(?P<port>\d+)"
    r"|(?:/dev/\S+|COM\d+)(?:,\d+)?)$")


def _mavlink_url(value: Any, path: str) -> str:
    url = text()(value, path)
    m = _URL_RE.match(url)
    if m is None:
        raise _fail(path, "must be a pymavlink connection string such as "
                          "'udpin:0.0.0.0:14540', 'tcp:127.0.0.1:5760' or '/dev/ttyUSB0,921600'",
                    value)
    if m.group("port") is not None and not 1 <= int(m.group("port")) <= 65535:
        raise _fail(path, "port must be 1..65535", value)
    return url


def _read_formation(value: Any, path: str, vehicles: tuple[VehicleSpec, ...]) -> Formation:
    s = _Section(value, path)
    ids = [v.id for v in vehicles]
    leader = next(v.id for v in vehicles if v.is_leader)

    opath = s.sub("offsets_enu_m")
    o = _Section(s.get("offsets_enu_m", lambda v, _p: v), opath)
    offsets: dict[str, tuple] = {}
    for vid in o.data:
        if vid not in ids:
            raise _fail(_join(opath, vid), "unknown vehicle id (vehicles: " + ", ".join(ids) + ")",
                        vid)
    for vid in ids:
        offsets[vid] = o.get(vid, vector(3, _ANY))
    o.close()
    if offsets[leader] != (0.0, 0.0, 0.0):
        raise _fail(_join(opath, leader), "the leader's offset must be [0, 0, 0] "
                                          "(offsets are relative to the leader)", offsets[leader])

    rpath = s.sub("receive_from")
    r = _Section(s.get("receive_from", lambda v, _p: v, {}), rpath)
    edges: list[GraphEdge] = []
    for fid in r.data:
        fpath = _join(rpath, fid)
        if fid not in ids:
            raise _fail(fpath, "unknown vehicle id (vehicles: " + ", ".join(ids) + ")", fid)
        if fid == leader:
            raise _fail(fpath, "the leader tracks the reference path and receives from no one",
                        r.data[fid])
        src = _Section(r.data[fid], fpath, what="a mapping {source_id: weight}")
        if not src.data:
            raise _fail(fpath, "must name at least one source vehicle", src.data)
        for sid in src.data:
            spath = _join(fpath, sid)
            if sid not in ids:
                raise _fail(spath, "unknown vehicle id (vehicles: " + ", ".join(ids) + ")", sid)
            if sid == fid:
                raise _fail(spath, "a vehicle cannot receive from itself (self-loop)", sid)
            w = src.get(sid, num(gt=0.0, le=100.0))
            edges.append(GraphEdge(follower_id=fid, source_id=sid, weight=w))
        src.close()
    r.known = list(r.data)  # every key already checked above
    r.close()
    s.close()

    # every follower must be reachable from the leader along source -> follower edges
    reach = {leader}
    changed = True
    while changed:
        changed = False
        for e in edges:
            if e.source_id in reach and e.follower_id not in reach:
                reach.add(e.follower_id)
                changed = True
    for vid in ids:
        if vid not in reach:
            srcs = [e.source_id for e in edges if e.follower_id == vid]
            why = (f"its sources ({', '.join(srcs)}) do not lead back to the leader"
                   if srcs else "it receives from no vehicle")
            raise MissionError(_join(rpath, vid),
                               f"follower {vid} cannot reach the leader {leader}: {why}")
    ordered = tuple(FormationOffset(vehicle_id=vid, offset_enu_m=offsets[vid]) for vid in ids)
    return Formation(offsets=ordered, edges=tuple(edges))


def _read_obstacles(value: Any, path: str) -> tuple[Obstacle, ...]:
    items = _list([] if value is None else value, path)
    out: list[Obstacle] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(items):
        p = f"{path}[{i}]"
        s = _Section(item, p)
        oid = s.get("id", text(ident=True))
        if oid in seen:
            raise _fail(s.sub("id"), f"duplicate obstacle id, already used by {path}[{seen[oid]}]",
                        oid)
        seen[oid] = i
        out.append(Obstacle(
            id=oid,
            center_enu_m=s.get("center_enu_m", vector(2, _ANY)),
            radius_m=s.get("radius_m", num(gt=0.0, le=100.0)),
            height_m=s.get("height_m", num(gt=0.0, le=500.0)),
            influence_distance_m=s.get("influence_distance_m", num(gt=0.0, le=100.0)),
        ))
        s.close()
    return tuple(out)


def _merge_file_obstacles(obstacles: tuple[Obstacle, ...],
                          from_file: tuple[Obstacle, ...]) -> tuple[Obstacle, ...]:
    """The mission's obstacles followed by the boundary file's points (ids must differ)."""
    ids = {o.id for o in obstacles}
    for o in from_file:
        if o.id in ids:
            raise MissionError("field.boundary", f"the field file's obstacle {o.id!r} has the id "
                                                 "of an obstacle in obstacles; rename one")
        ids.add(o.id)
    return obstacles + from_file


def _read_guidance(value: Any, path: str) -> GuidanceConfig:
    s = _Section({} if value is None else value, path)
    g = GuidanceConfig(
        k_attraction=s.get("k_attraction", _POS, 3.0),
        k_repulsion=s.get("k_repulsion", _POS, 0.5),
        cruise_speed_m_s=s.get("cruise_speed_m_s", num(gt=0.0, le=15.0), 1.0),
        vertical_speed_m_s=s.get("vertical_speed_m_s", num(gt=0.0, le=5.0), 0.5),
        max_accel_m_s2=s.get("max_accel_m_s2", num(gt=0.0, le=10.0), 1.0),
        max_jerk_m_s3=s.get("max_jerk_m_s3", num(gt=0.0, le=100.0), 2.0),
        vortex_gain=s.get("vortex_gain", num(ge=0.0, le=10.0), 1.0),
        max_repulsive_accel_m_s2=s.get("max_repulsive_accel_m_s2", num(gt=0.0, le=50.0), 8.0),
        deflection_damping_ratio=s.get("deflection_damping_ratio", num(gt=0.0, le=5.0), 1.0),
        max_deflection_accel_m_s2=s.get("max_deflection_accel_m_s2", num(gt=0.0, le=10.0), 1.5),
        max_deflection_speed_m_s=s.get("max_deflection_speed_m_s", num(gt=0.0, le=15.0), 1.0),
        vortex_lookahead_s=s.get("vortex_lookahead_s", num(ge=0.0, le=10.0), 1.0),
        planning_margin_m=s.get("planning_margin_m", num(ge=0.0, le=10.0), 0.3),
        prediction_s=s.get("prediction_s", num(ge=0.0, le=10.0), 0.4),
        lane_heading_deg=s.get("lane_heading_deg", optional(num(gt=-360.0, le=360.0)), None),
        edge_overlap_m=s.get("edge_overlap_m", num(ge=0.0, le=10.0), 0.1),
        end_overshoot_m=s.get("end_overshoot_m", num(ge=0.0, le=10.0), 0.3),
        join_height_m=s.get("join_height_m", num(ge=0.0, le=50.0), 1.0),
        join_duration_s=s.get("join_duration_s", num(gt=0.0, le=60.0), 4.0),
        separation_activation_m=s.get("separation_activation_m", num(ge=0.0, le=10.0), 0.9),
        separation_gain_per_m=s.get("separation_gain_per_m", num(ge=0.0, le=100.0), 5.0),
        separation_max_m=s.get("separation_max_m", num(ge=0.0, le=5.0), 0.4),
    )
    s.close()
    return g


def _read_gains(value: Any, path: str, defaults: Mapping[str, Any]) -> SlidingModeGains:
    s = _Section({} if value is None else value, path)
    d = defaults
    pos3 = per_axis(_POS)
    allow_big_lambda = s.get("allow_paper_lambda", boolean, False)
    def lam_elem(value: Any, p: str) -> float:
        v = num(gt=0.0, le=2.0)(value, p)
        if v >= 1.0 and not allow_big_lambda:
            raise _fail(p, "must be < 1: finite-time convergence needs 0 < lambda < 1 "
                           "(Table I's 1.2 is outside it; set allow_paper_lambda: true in this "
                           "block to fly it anyway)", value)
        return v

    lam = s.get("lambda", per_axis(lam_elem), (d["lambda"],) * 3)
    kwargs = dict(
        c1=s.get("c1", pos3, pos3(d["c1"], "")),
        c2=s.get("c2", pos3, pos3(d["c2"], "")),
        c3=s.get("c3", pos3, pos3(d["c3"], "")),
        alpha=s.get("alpha", per_axis(num(gt=0.0, lt=1.0)), pos3(d["alpha"], "")),
        rho1=s.get("rho1", per_axis(_NONNEG), pos3(d["rho1"], "")),
        rho2=s.get("rho2", per_axis(_NONNEG), pos3(d["rho2"], "")),
        lambda_=lam,
        k1_init=s.get("k1_init", per_axis(_NONNEG), pos3(d["k1_init"], "")),
        k2_init=s.get("k2_init", per_axis(_NONNEG), pos3(d["k2_init"], "")),
        sig_mode=s.get("sig_mode", choice(SIG_MODES), d["sig_mode"]),
        sig_eps=s.get("sig_eps", _POS, d["sig_eps"]),
        sign_mode=s.get("sign_mode", choice(SIGN_MODES), d["sign_mode"]),
        sign_eps=s.get("sign_eps", _POS, d["sign_eps"]),
        adaptive=s.get("adaptive", choice(ADAPTIVE_MODES), d["adaptive"]),
        leak_per_s=s.get("leak_per_s", _NONNEG, d["leak_per_s"]),
        k1_max=s.get("k1_max", _POS, d["k1_max"]),
        k2_max=s.get("k2_max", _POS, d["k2_max"]),
    )
    if "adapt_dead_zone_m_s" in d:              # the position law only
        kwargs["adapt_dead_zone_m_s"] = s.get("adapt_dead_zone_m_s", num(ge=0.0, le=5.0),
                                              d["adapt_dead_zone_m_s"])
    s.close()
    if kwargs["adaptive"] == "bounded":
        for key, kmax in (("k1_init", "k1_max"), ("k2_init", "k2_max")):
            if max(kwargs[key]) > kwargs[kmax]:
                raise _fail(s.sub(key), f"must be <= {kmax} ({kwargs[kmax]:g}) with "
                                        "adaptive: bounded", list(kwargs[key]))
    return SlidingModeGains(**kwargs)


def _yaw_or_boot(value: Any, path: str) -> float | None:
    """control.yaw_deg: a number [deg; ENU] or ``boot`` (hold each vehicle's boot heading)."""
    if value is None or value == "boot":
        return None
    return num(gt=-360.0, le=360.0)(value, path)


def _read_control(value: Any, path: str) -> ControlConfig:
    s = _Section({} if value is None else value, path)
    c = ControlConfig(
        rate_hz=s.get("rate_hz", num(ge=10.0, le=1000.0), 100.0),
        position=_read_gains(s.raw("position", None), s.sub("position"), _POSITION_DEFAULTS),
        attitude=_read_gains(s.raw("attitude", None), s.sub("attitude"), _ATTITUDE_DEFAULTS),
        max_tilt_deg=s.get("max_tilt_deg", num(gt=0.0, le=60.0), 25.0),
        yaw_deg=s.get("yaw_deg", _yaw_or_boot, None),
        yaw_slew_rate_deg_s=s.get("yaw_slew_rate_deg_s", num(gt=0.0, le=360.0), 45.0),
        max_heading_error_deg=s.get("max_heading_error_deg", num(gt=0.0, le=180.0), 10.0),
        max_thrust_fraction=s.get("max_thrust_fraction", num(gt=0.0, le=1.0), 0.9),
        min_thrust_fraction=s.get("min_thrust_fraction", num(ge=0.0, lt=1.0), 0.1),
        velocity_blend_omega_rad_s=s.get("velocity_blend_omega_rad_s",
                                         num(ge=0.0, le=50.0), 0.0),
        law=s.get("law", choice(LAWS), "aiftsmc"),
    )
    s.close()
    if c.min_thrust_fraction >= c.max_thrust_fraction:
        raise _fail(s.sub("min_thrust_fraction"),
                    f"must be < max_thrust_fraction ({c.max_thrust_fraction:g})",
                    c.min_thrust_fraction)
    att = c.attitude
    if (att.sig_mode == "smooth") != (att.sign_mode == "tanh"):
        raise _fail(s.sub("attitude.sign_mode"),
                    "the attitude inner loop smooths both terms or neither: use sig_mode: "
                    "smooth with sign_mode: tanh, or literal with literal", att.sign_mode)
    return c


def _read_autopilot(value: Any, path: str) -> AutopilotConfig:
    s = _Section({} if value is None else value, path)
    a = AutopilotConfig(
        inner_loop=s.get("inner_loop", choice(INNER_LOOPS), "px4"),
        physics_rate_hz=s.get("physics_rate_hz", num(ge=100.0, le=20000.0), 1000.0),
        hover_thrust=s.get("hover_thrust", optional(num(gt=0.0, lt=1.0)), None),
        command_filter_omega_rad_s=s.get("command_filter_omega_rad_s", num(gt=0.0, le=1000.0),
                                         25.0),
        estimator=s.get("estimator", choice(("auto", "ekf", "ideal")), "ideal"),
    )
    s.close()
    return a


def _read_wind(value: Any, path: str) -> WindConfig:
    s = _Section({"model": "none"} if value is None else value, path)
    model = s.get("model", choice(WIND_MODELS))
    allowed = WIND_MODEL_KEYS[model]
    zero3 = (0.0, 0.0, 0.0)
    one3 = (1.0, 1.0, 1.0)
    vec = vector(3, _ANY)
    nonneg3 = vector(3, _NONNEG)
    # defaults = those of the sim_bridge.dynamics.wind builders
    spec: dict[str, tuple[Conv, Any]] = {
        "force_scale": (vector(3, num(ge=0.0, le=10.0)), one3),
        "torque_scale": (vector(3, num(ge=0.0, le=10.0)), one3),
        "force_enu_n": (vec, zero3),
        "torque_body_n_m": (vec, zero3),
        "mean_force_enu_n": (vec, zero3),
        "force_amplitude_n": (nonneg3, (1.0, 1.0, 0.3)),
        "torque_amplitude_n_m": (nonneg3, (0.02, 0.02, 0.02)),
        "mean_interval_s": (_POS, 8.0),
        "duration_s": (vector(2, _POS), (1.0, 4.0)),
        "sigma_force_n": (nonneg3, (0.5, 0.5, 0.2)),
        "sigma_torque_n_m": (nonneg3, (0.02, 0.02, 0.02)),
        "correlation_time_s": (_POS, 2.0),
        "horizon_s": (num(gt=0.0, le=86400.0), 1200.0),
        "table_dt_s": (num(gt=0.0, le=1.0), 0.01),
        "seed": (integer(ge=0), 0),
    }
    vals = {key: (s.get(key, conv, dflt) if key in allowed else dflt)
            for key, (conv, dflt) in spec.items()}
    s.close(allowed_note=f" for wind model '{model}'")
    if "duration_s" in allowed and vals["duration_s"][0] > vals["duration_s"][1]:
        raise _fail(s.sub("duration_s"), "must be [min_s, max_s] with min_s <= max_s",
                    list(vals["duration_s"]))
    return WindConfig(model=model, **vals)


def _read_timing(value: Any, path: str) -> TimingConfig:
    s = _Section({} if value is None else value, path)
    if s.has("hover_before_landing_s"):          # removed key: never held the vehicles
        raise MissionError(s.sub("hover_before_landing_s"),
                           "this key was removed: it never held the vehicles (the descent "
                           "starts at the end of the last lane); delete it from the file")
    t = TimingConfig(
        hover_after_takeoff_s=s.get("hover_after_takeoff_s", num(ge=0.0, le=600.0), 3.0),
        transient_s=s.get("transient_s", num(ge=0.0, le=600.0), 10.0),
        land_timeout_s=s.get("land_timeout_s", num(gt=0.0, le=3600.0), 60.0),
    )
    s.close()
    return t


def _read_safety(value: Any, path: str) -> SafetyConfig:
    s = _Section({} if value is None else value, path)
    c = SafetyConfig(
        min_separation_m=s.get("min_separation_m", num(gt=0.0, le=100.0), 0.7),
        min_obstacle_clearance_m=s.get("min_obstacle_clearance_m", num(ge=0.0, le=100.0), 0.3),
        max_tilt_deg=s.get("max_tilt_deg", num(gt=0.0, lt=90.0), 35.0),
        geofence_margin_m=s.get("geofence_margin_m", num(ge=0.0, le=1000.0), 3.0),
        max_altitude_m=s.get("max_altitude_m", num(gt=0.0, le=500.0), 6.0),
        link_loss_action=s.get("link_loss_action", choice(LINK_LOSS_ACTIONS), "hold"),
        link_timeout_s=s.get("link_timeout_s", num(gt=0.0, le=60.0), 1.0),
    )
    s.close()
    return c


def _read_sim(value: Any, path: str) -> SimConfig:
    s = _Section({} if value is None else value, path)
    c = SimConfig(
        duration_limit_s=s.get("duration_limit_s", num(gt=0.0, le=86400.0), 900.0),
        seed=s.get("seed", integer(ge=0), 0),
    )
    s.close()
    return c


def _signing_key_path(base_dir: Path | None) -> Conv:
    """A key file path (relative to the mission file), checked like ``companion fly`` reads it:
    present, owner-only, 32 bytes.  The key is not kept."""
    def conv(value: Any, path: str) -> str:
        from companion.transport.signing import SigningKeyError, load_signing_key

        raw = text()(value, path)
        try:
            p = Path(raw).expanduser()
        except RuntimeError:                 # ~user of an unknown user
            raise _fail(path, "the home directory in the path is unknown", value) from None
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        try:
            load_signing_key(p)
        except SigningKeyError as exc:
            raise MissionError(path, exc.problem + f" ({p})") from None
        return str(p)

    return conv


def _read_spray(value: Any, path: str) -> SprayConfig | None:
    if value is None:
        return None
    s = _Section(value, path)
    command = s.get("command", choice(SPRAY_COMMANDS), "do_set_actuator")
    allowed = SPRAY_COMMAND_KEYS[command]
    unit = num(ge=-1.0, le=1.0)
    pwm = num(ge=500.0, le=2500.0)
    spec: dict[str, tuple[Conv, Any]] = {
        "actuator": (integer(ge=1, le=6), 1), "actuator_set": (integer(ge=0, le=255), 0),
        "on_value": (unit, 1.0), "off_value": (unit, -1.0),
        "servo_instance": (integer(ge=1, le=255), 9),
        "on_pwm_us": (pwm, 1900.0), "off_pwm_us": (pwm, 1100.0),
    }
    vals = {key: (s.get(key, conv, dflt) if key in allowed else dflt)
            for key, (conv, dflt) in spec.items()}
    c = SprayConfig(command=command, **vals,
                    min_ground_speed_m_s=s.get("min_ground_speed_m_s", num(ge=0.0, le=20.0), 0.3),
                    detour_off_m=s.get("detour_off_m", num(gt=0.0, le=10.0), 0.5))
    s.close(allowed_note=f" for spray command '{command}'")
    on_off = (c.on_value, c.off_value) if command == "do_set_actuator" else (c.on_pwm_us,
                                                                           c.off_pwm_us)
    if on_off[0] == on_off[1]:
        key = "off_value" if command == "do_set_actuator" else "off_pwm_us"
        raise _fail(s.sub(key), "must differ from the on value (the boom would never switch)",
                    on_off[1])
    return c


def _read_transport(value: Any, path: str, base_dir: Path | None = None) -> TransportConfig:
    s = _Section({} if value is None else value, path)
    c = TransportConfig(
        setpoint_rate_hz=s.get("setpoint_rate_hz", num(ge=5.0, le=250.0), 100.0),
        heartbeat_rate_hz=s.get("heartbeat_rate_hz", num(ge=0.2, le=10.0), 1.0),
        command_ack_timeout_s=s.get("command_ack_timeout_s", num(gt=0.0, le=30.0), 1.0),
        command_retries=s.get("command_retries", integer(ge=0, le=20), 3),
        configure_streams=s.get("configure_streams", boolean, True),
        signing_key_file=s.get("signing_key_file", _signing_key_path(base_dir), None),
    )
    s.close()
    return c


# --------------------------------------------------------------------------- cross-checks
def _check_field_fits_formation(m: Mission) -> None:
    """A field narrower everywhere than the formation's sprayed width cannot be flown."""
    from companion.fields.import_field import widest_inscribed_circle_m

    fld = m.field
    offs = [o.offset_enu_m for o in m.formation.offsets]
    span = max((math.dist(a[:2], b[:2]) for a in offs for b in offs), default=0.0)
    need = span + fld.swath_width_m
    have = widest_inscribed_circle_m(fld.boundary_enu_m, fld.holes_enu_m)
    if have < need:
        src = fld.source
        where = f"{src.file} {src.feature}: " if src is not None else ""
        minus = " minus its holes" if fld.holes_enu_m else ""
        raise MissionError("field.boundary" if src is not None else "field.boundary_enu_m",
                           f"{where}too small for the formation: the widest circle that fits "
                           f"in the field{minus} is {have:.2f} m across, the formation needs "
                           f"{need:.2f} m (vehicles {span:.2f} m apart plus a "
                           f"{fld.swath_width_m:g} m swath)")


def _cross_check(m: Mission) -> None:
    safety, fld = m.safety, m.field
    # formation: distinct places, at least min_separation_m apart
    offs = m.formation.offsets
    for i, a in enumerate(offs):
        for b in offs[i + 1:]:
            d = math.dist(a.offset_enu_m, b.offset_enu_m)
            p = f"formation.offsets_enu_m.{b.vehicle_id}"
            if d < 1e-9:
                raise _fail(p, f"{b.vehicle_id} and {a.vehicle_id} have the same offset: "
                               "two vehicles in the same place", list(b.offset_enu_m))
            if d < safety.min_separation_m:
                raise _fail(p, f"{b.vehicle_id} is {d:.3g} m from {a.vehicle_id}, closer than "
                               f"safety.min_separation_m ({safety.min_separation_m:g})",
                            list(b.offset_enu_m))
    _check_field_fits_formation(m)
    # start positions: apart, inside the geofence, not inside an obstacle
    vs = m.vehicles
    for i, a in enumerate(vs):
        for j in range(i + 1, len(vs)):
            b = vs[j]
            d = math.dist(a.start_enu_m, b.start_enu_m)
            if d < safety.min_separation_m:
                raise _fail(f"vehicles[{j}].start_enu_m",
                            f"{b.id} starts {d:.3g} m from {a.id}, closer than "
                            f"safety.min_separation_m ({safety.min_separation_m:g})",
                            list(b.start_enu_m))
    for j, v in enumerate(vs):
        out_by = geometry.distance_outside_polygon(v.start_enu_m[:2], fld.boundary_enu_m)
        if out_by > safety.geofence_margin_m:
            raise _fail(f"vehicles[{j}].start_enu_m",
                        f"{v.id} starts {out_by:.3g} m outside the field, beyond "
                        f"safety.geofence_margin_m ({safety.geofence_margin_m:g})",
                        list(v.start_enu_m))
        for ob in m.obstacles:
            gap_m = math.dist(v.start_enu_m[:2], ob.center_enu_m) - ob.radius_m
            if gap_m < safety.min_separation_m / 2:
                raise _fail(f"vehicles[{j}].start_enu_m",
                            f"{v.id} starts on obstacle {ob.id}", list(v.start_enu_m))
    # obstacles inside the field
    for k, ob in enumerate(m.obstacles):
        if not geometry.point_in_polygon(ob.center_enu_m, fld.boundary_enu_m):
            raise _fail(f"obstacles[{k}].center_enu_m",
                        f"obstacle {ob.id} is outside the field boundary", list(ob.center_enu_m))
    # heights and tilts
    if fld.working_height_m > safety.max_altitude_m:
        raise _fail("field.working_height_m",
                    f"must be <= safety.max_altitude_m ({safety.max_altitude_m:g})",
                    fld.working_height_m)
    if m.control.max_tilt_deg >= safety.max_tilt_deg:
        raise _fail("control.max_tilt_deg",
                    f"must be < safety.max_tilt_deg ({safety.max_tilt_deg:g}), or every "
                    "saturated command would trigger the tilt failsafe", m.control.max_tilt_deg)
    # rates: whole number of physics steps per control tick
    ratio = m.autopilot.physics_rate_hz / m.control.rate_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise _fail("control.rate_hz",
                    f"must divide autopilot.physics_rate_hz ({m.autopilot.physics_rate_hz:g}) "
                    "into a whole number of physics steps", m.control.rate_hz)
    # precomputed wind tables must last the whole run
    if "horizon_s" in WIND_MODEL_KEYS[m.wind.model] and m.wind.horizon_s < m.sim.duration_limit_s:
        raise _fail("wind.horizon_s", f"must be >= sim.duration_limit_s "
                                      f"({m.sim.duration_limit_s:g}) so the table lasts the run",
                    m.wind.horizon_s)
    # the position law takes one value per gain for x, y, z
    m.position_smc_kwargs()
    # hover must be possible with the thrust limit
    vm = m.vehicle_model
    t_avail = 4.0 * vm.max_thrust_per_motor_n * m.control.max_thrust_fraction
    if t_avail <= vm.mass_kg * vm.gravity_m_s2:
        raise _fail("vehicle_model.max_thrust_per_motor_n",
                    f"4 motors x {vm.max_thrust_per_motor_n:g} N x control.max_thrust_fraction "
                    f"({m.control.max_thrust_fraction:g}) cannot lift "
                    f"{vm.mass_kg:g} kg x {vm.gravity_m_s2:g} m/s^2", vm.max_thrust_per_motor_n)


# --------------------------------------------------------------------------- entry points
_TOP_KEYS = ("schema_version", "name", "description", "field", "vehicle_model", "vehicles",
             "formation", "obstacles", "guidance", "control", "autopilot", "wind", "timing",
             "safety", "sim", "transport", "spray")


def mission_from_dict(data: Mapping[str, Any], *, source: str | None = None) -> Mission:
    """Validate a mission given as a (YAML-like) mapping; raises :class:`MissionError`."""
    s = _Section(data, "", what="a mapping (the mission document)")
    version = s.get("schema_version", integer())
    if version != SCHEMA_VERSION:
        raise _fail("schema_version", f"unsupported schema version; this companion reads "
                                      f"version {SCHEMA_VERSION}", version)
    name = s.get("name", text(ident=False))
    description = s.get("description", text(allow_empty=True), "")
    base_dir = Path(source).resolve().parent if source else Path.cwd()
    fld, file_obstacles = _read_field(s.get("field", lambda v, _p: v), "field", base_dir)
    vehicle_model = _read_vehicle_model(s.raw("vehicle_model", None), "vehicle_model")
    vehicles = _read_vehicles(s.get("vehicles", lambda v, _p: v), "vehicles")
    formation = _read_formation(s.get("formation", lambda v, _p: v), "formation", vehicles)
    obstacles = _read_obstacles(s.raw("obstacles", None), "obstacles")
    obstacles = _merge_file_obstacles(obstacles, file_obstacles)
    guidance = _read_guidance(s.raw("guidance", None), "guidance")
    control = _read_control(s.raw("control", None), "control")
    autopilot = _read_autopilot(s.raw("autopilot", None), "autopilot")
    wind = _read_wind(s.raw("wind", None), "wind")
    timing = _read_timing(s.raw("timing", None), "timing")
    safety = _read_safety(s.raw("safety", None), "safety")
    sim = _read_sim(s.raw("sim", None), "sim")
    base_dir = Path(source).parent if source else None
    transport = _read_transport(s.raw("transport", None), "transport", base_dir)
    spray = _read_spray(s.raw("spray", None), "spray")
    s.close()
    m = Mission(schema_version=version, name=name, description=description, field=fld,
                vehicle_model=vehicle_model, vehicles=vehicles, formation=formation,
                obstacles=obstacles, guidance=guidance, control=control, autopilot=autopilot,
                wind=wind, timing=timing, safety=safety, sim=sim, transport=transport,
                source=source, spray=spray)
    _cross_check(m)
    return m


def load_mission(src: str | Path | Mapping[str, Any]) -> Mission:
    """Load and validate a mission from a YAML file path or an already-parsed mapping.

    Raises
    ------
    MissionError
        On any problem, with the YAML key path first in the message; a YAML syntax error
        names the line and column; a missing file says so.
    """
    if isinstance(src, Mapping):
        return mission_from_dict(src)
    path = Path(src)
    try:
        text_ = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError("", f"{path}: cannot read mission file: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise MissionError("", f"{path}: line {line}: not UTF-8 text (byte "
                               f"0x{exc.object[exc.start]:02x} at offset {exc.start})") from exc
    data = _parse_yaml(text_, str(path))
    if data is None:
        raise MissionError("", f"{path}: the mission file is empty")
    return mission_from_dict(data, source=str(path))
