"""Mission sections of the vehicles: ``vehicle_model``, ``vehicles`` and ``formation``.

``vehicle_model`` takes its airframe defaults from :mod:`flightcore.vehicle`, ``vehicles``
holds ids, roles, starts and MAVLink endpoints, ``formation`` the offsets and graph.
"""

from __future__ import annotations

import re
from typing import Any

from companion.errors import MissionError
from companion.mission.convert import (
    ANY,
    NONNEG,
    POS,
    Section,
    _join,
    as_list,
    choice,
    fail,
    integer,
    num,
    optional,
    text,
    vector,
)
from companion.mission.schema import (
    ROLES,
    Formation,
    FormationOffset,
    GraphEdge,
    MavlinkEndpoint,
    VehicleModel,
    VehicleSpec,
)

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
    """Return the default airframe parameters.

    They are the field defaults of ``sim_bridge.dynamics.params.QuadrotorParams`` where it
    defines them, else the fallback.
    """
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
        elif f.default_factory is not dataclasses.MISSING:
            val = f.default_factory()
        else:
            continue
        out[f.name] = tuple(float(x) for x in val) if f.name in _VEC3_PARAMS else float(val)
    return out



def read_vehicle_model(value: Any, path: str) -> VehicleModel:
    """Read the ``vehicle_model`` section at ``path`` (absent keys: the airframe defaults)."""
    defaults = vehicle_model_defaults()
    s = Section({} if value is None else value, path)
    vals = {}
    for key, dflt in defaults.items():
        # drag and rotor inertia may be 0 (the paper's drag-free, gyro-free model), as in
        # QuadrotorParams; everything else must be > 0
        elem = NONNEG if key in _MAY_BE_ZERO else POS
        conv = vector(3, elem) if key in _VEC3_PARAMS else elem
        vals[key] = s.get(key, conv, dflt)
    s.close()
    return VehicleModel(**vals)


def read_vehicles(value: Any, path: str) -> tuple[VehicleSpec, ...]:
    """Read the ``vehicles`` list at ``path``: unique ids and system ids, one leader."""
    items = as_list(value, path, min_len=1)
    out: list[VehicleSpec] = []
    seen_ids: dict[str, int] = {}
    seen_sys: dict[int, int] = {}
    for i, item in enumerate(items):
        p = f"{path}[{i}]"
        s = Section(item, p)
        vid = s.get("id", text(ident=True))
        if vid in seen_ids:
            raise fail(s.sub("id"),
                       f"duplicate vehicle id, already used by {path}[{seen_ids[vid]}]", vid)
        seen_ids[vid] = i
        role = s.get("role", choice(ROLES))
        start = s.get("start_enu_m", vector(3, ANY))
        if start[2] < 0.0:
            raise fail(f"{s.sub('start_enu_m')}[2]", "must be >= 0 (on or above the ground)",
                       start[2])
        yaw = s.get("start_yaw_deg", num(gt=-360.0, le=360.0), 0.0)
        if s.has("mavlink"):
            m = Section(s.data["mavlink"], s.sub("mavlink"))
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
            raise fail(sys_path, f"duplicate MAVLink system id: {items[j].get('id', j)!s} "
                                  f"({path}[{j}]) already uses it", sysid)
        seen_sys[sysid] = i
        origin = s.get("origin_enu_m", optional(vector(3, ANY)), None)
        s.close()
        out.append(VehicleSpec(
            id=vid, role=role, start_enu_m=start, start_yaw_deg=yaw,
            mavlink=MavlinkEndpoint(url=url, system_id=sysid, component_id=compid),
            origin_enu_m=start if origin is None else origin,
            origin_from_start=origin is None))
    leaders = [v.id for v in out if v.is_leader]
    if len(leaders) != 1:
        raise fail(path, f"exactly one vehicle must have role: leader, found {len(leaders)}",
                   leaders)
    return tuple(out)


_URL_RE = re.compile(
    r"^(?:(?:udpin|udpout|udp|udpbcast|tcp|tcpin):[^:\s]+:(?P<port>\d+)"
    r"|(?:/dev/\S+|COM\d+)(?:,\d+)?)$")


def _mavlink_url(value: Any, path: str) -> str:
    url = text()(value, path)
    m = _URL_RE.match(url)
    if m is None:
        raise fail(path, "must be a pymavlink connection string such as "
                          "'udpin:0.0.0.0:14540', 'tcp:127.0.0.1:5760' or '/dev/ttyUSB0,921600'",
                   value)
    if m.group("port") is not None and not 1 <= int(m.group("port")) <= 65535:
        raise fail(path, "port must be 1..65535", value)
    return url


def read_formation(value: Any, path: str, vehicles: tuple[VehicleSpec, ...]) -> Formation:
    """Read the ``formation`` section at ``path``: an offset per vehicle and the graph edges."""
    s = Section(value, path)
    ids = [v.id for v in vehicles]
    leader = next(v.id for v in vehicles if v.is_leader)

    opath = s.sub("offsets_enu_m")
    o = Section(s.get("offsets_enu_m", lambda v, _p: v), opath)
    offsets: dict[str, tuple] = {}
    for vid in o.data:
        if vid not in ids:
            raise fail(_join(opath, vid), "unknown vehicle id (vehicles: " + ", ".join(ids) + ")",
                       vid)
    for vid in ids:
        offsets[vid] = o.get(vid, vector(3, ANY))
    o.close()
    if offsets[leader] != (0.0, 0.0, 0.0):
        raise fail(_join(opath, leader), "the leader's offset must be [0, 0, 0] "
                                          "(offsets are relative to the leader)", offsets[leader])

    rpath = s.sub("receive_from")
    r = Section(s.get("receive_from", lambda v, _p: v, {}), rpath)
    edges: list[GraphEdge] = []
    for fid in r.data:
        fpath = _join(rpath, fid)
        if fid not in ids:
            raise fail(fpath, "unknown vehicle id (vehicles: " + ", ".join(ids) + ")", fid)
        if fid == leader:
            raise fail(fpath, "the leader tracks the reference path and receives from no one",
                       r.data[fid])
        src = Section(r.data[fid], fpath, what="a mapping {source_id: weight}")
        if not src.data:
            raise fail(fpath, "must name at least one source vehicle", src.data)
        for sid in src.data:
            spath = _join(fpath, sid)
            if sid not in ids:
                raise fail(spath, "unknown vehicle id (vehicles: " + ", ".join(ids) + ")", sid)
            if sid == fid:
                raise fail(spath, "a vehicle cannot receive from itself (self-loop)", sid)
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
