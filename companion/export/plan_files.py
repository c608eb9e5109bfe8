"""The mission's plan in the operator's tools: QGroundControl ``.plan`` and GeoJSON.

Every vehicle's planned track is the leader's coverage path shifted by its formation offset.
Its spray stretches are where that track is over the sprayable area (field minus holes) on a
lane: the same rule the companion's spray gate applies in flight (less the speed and detour
conditions, which depend on the flight).

``.plan`` (QGroundControl plan file, format version 1; one per vehicle): a take-off item, a
survey complex item (version 5) whose polygon is the field's outer ring and whose generated
items are the vehicle's track as NAV_WAYPOINTs with the mission's spray command
(DO_SET_ACTUATOR / DO_SET_SERVO items) where the spray switches, then a land item; the
geofence is the field grown by ``safety.geofence_margin_m`` (inclusion), every hole as an
exclusion polygon and every obstacle as an exclusion circle.  QGroundControl keeps the saved
items of a survey (it regenerates transects only when the survey is edited), so what it shows
is what the companion flies.  The keys and versions are those QGroundControl's loaders check
(PlanMasterController, MissionController v2, SurveyComplexItem v5, TransectStyleComplexItem v2,
CameraCalc v2, GeoFenceController v2); ``tests/companion/_qgc_plan_schema.py`` checks them.

GeoJSON (RFC 7946, ``[lon, lat]``): the field with its holes, the geofence, the obstacles
(Points with ``radius_m``), and per vehicle its path (LineString) and its spray stretches
(MultiLineString).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from companion.fields.geodesy import enu_to_wgs84
from companion.mission.schema import Mission
from companion.spray import spray_value

__all__ = ["VehicleTrack", "vehicle_tracks", "qgc_plan", "geojson_plan", "write_plan_files"]

PX4_FIRMWARE = 12        # MAV_AUTOPILOT_PX4
QUADROTOR = 2            # MAV_TYPE_QUADROTOR
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_MISSION = 2
NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF = 16, 21, 22
MANUAL_CAMERA = "Manual (no camera specs)"      # QGC's canonical name (not translated)


@dataclass(frozen=True, slots=True)
class VehicleTrack:
    """One vehicle's planned coverage track [m; ENU] and where it sprays."""

    vehicle_id: str
    start_enu_m: tuple[float, float, float]
    path_xy_enu_m: np.ndarray                   # (N, 2): the leader's path + offset
    kinds: tuple[str, ...]                      # (N-1,) lane / turn / transit
    spray_xy_enu_m: tuple[np.ndarray, ...]      # (2, 2) segments: start, end of spraying


def vehicle_tracks(mission: Mission, plan) -> dict[str, VehicleTrack]:
    """Per vehicle: the coverage path shifted by its offset and its spray stretches."""
    f = mission.field
    sprayable = Polygon(f.boundary_enu_m, [list(h) for h in f.holes_enu_m])
    cov = plan.coverage
    kinds = cov.segment_kinds or ("lane",) * (len(cov.waypoints_xy_enu_m) - 1)
    out = {}
    for v in mission.vehicles:
        off = np.asarray(mission.formation.offset_enu_m(v.id)[:2], dtype=float)
        path = cov.waypoints_xy_enu_m + off
        spray = []
        for k, kind in enumerate(kinds):
            if kind != "lane":
                continue
            seg = LineString([path[k], path[k + 1]])
            inside = seg.intersection(sprayable)
            for g in getattr(inside, "geoms", [inside]):
                if isinstance(g, LineString) and g.length > 1e-6:
                    c = np.asarray(g.coords)
                    # order along the direction of flight
                    if np.dot(c[-1] - c[0], path[k + 1] - path[k]) < 0:
                        c = c[::-1]
                    spray.append(np.array([c[0], c[-1]]))
        out[v.id] = VehicleTrack(v.id, v.start_enu_m, path, tuple(kinds), tuple(spray))
    return out


def _ll(xy, mission: Mission) -> list[list[float]]:
    """[[lat, lon], ...] (QGroundControl order) of mission-ENU points, 1e-9 deg (0.1 mm)."""
    ll = enu_to_wgs84(np.asarray(xy, dtype=float).reshape(-1, 2), mission.field.geodetic_origin)
    return [[round(float(a), 9), round(float(b), 9)] for a, b in ll]


def _nan_to_null(params):
    return [None if (isinstance(p, float) and not math.isfinite(p)) else p for p in params]


def _item(seq: int, command: int, frame: int, params, altitude: float | None = None) -> dict:
    """Build a QGroundControl SimpleItem (MissionItem.cc keys); NaN params are saved as null."""
    it = {"type": "SimpleItem", "autoContinue": True, "command": int(command),
          "doJumpId": int(seq), "frame": int(frame), "params": _nan_to_null(list(params))}
    if altitude is not None:
        it.update({"AMSLAltAboveTerrain": None, "Altitude": float(altitude),
                   "AltitudeMode": 1})
    return it


def _spray_item(seq: int, mission: Mission, on: bool) -> dict:
    s = mission.spray
    if s is None:
        raise ValueError("_spray_item needs a mission with a spray section")
    if s.command == "do_set_actuator":
        p = [math.nan] * 6
        p[s.actuator - 1] = spray_value(s, on)
        return _item(seq, 187, FRAME_MISSION, p + [float(s.actuator_set)])
    return _item(seq, 183, FRAME_MISSION, [float(s.servo_instance), spray_value(s, on),
                                           0, 0, 0, 0, 0])


def _waypoint(seq: int, xy, mission: Mission) -> dict:
    (lat, lon), = _ll([xy], mission)
    h = mission.field.working_height_m
    return _item(seq, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, [0, 0, 0, math.nan, lat, lon, h],
                 altitude=h)


def _survey_items(track: VehicleTrack, mission: Mission, first_seq: int) -> list[dict]:
    """Return the vehicle's track as waypoints, with spray on/off items where the spray switches."""
    items: list[dict] = []
    seq = first_seq
    path, kinds = track.path_xy_enu_m, track.kinds
    events = []                    # (segment index, position along it, point, on)
    for seg in track.spray_xy_enu_m:
        for pt, on in ((seg[0], True), (seg[1], False)):
            k = _segment_of(path, kinds, pt)
            events.append((k, float(np.hypot(*(pt - path[k]))), pt, on))
    events.sort(key=lambda e: (e[0], e[1], not e[3]))
    ev = 0
    for k in range(len(path)):
        items.append(_waypoint(seq, path[k], mission))
        seq += 1
        while ev < len(events) and events[ev][0] == k:
            _k, d, pt, on = events[ev]
            if d > 1e-6:
                items.append(_waypoint(seq, pt, mission))
                seq += 1
            if mission.spray is not None:
                items.append(_spray_item(seq, mission, on))
                seq += 1
            ev += 1
    return items


def _segment_of(path, kinds, pt) -> int:
    best, best_d = 0, math.inf
    for k, kind in enumerate(kinds):
        if kind != "lane":
            continue
        d = LineString([path[k], path[k + 1]]).distance(shapely.Point(pt))
        if d < best_d - 1e-12:
            best, best_d = k, d
    return best


def qgc_plan(mission: Mission, plan, vehicle_id: str) -> dict:
    """Build the QGroundControl plan (a dict ready for ``json.dump``) of one vehicle."""
    track = vehicle_tracks(mission, plan)[vehicle_id]
    f, g, sf = mission.field, mission.guidance, mission.safety
    start = track.start_enu_m
    (home_lat, home_lon), = _ll([start[:2]], mission)
    home_alt = f.geodetic_origin.alt_amsl_m + float(start[2])
    h = f.working_height_m
    items = [_item(1, NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT,
                   [0, 0, 0, math.nan, home_lat, home_lon, h], altitude=h)]
    inner = _survey_items(track, mission, 2)
    heading_deg = math.degrees(plan.coverage.lane_direction_rad)
    cov = plan.coverage
    survey = {
        "type": "ComplexItem", "complexItemType": "survey", "version": 5,
        # QGC's grid angle is a compass bearing of the transects; ours is ENU from East, CCW
        "angle": round((90.0 - heading_deg) % 180.0, 6),
        "entryLocation": 0, "flyAlternateTransects": False, "splitConcavePolygons": True,
        "polygon": _ll(f.boundary_enu_m, mission),
        "TransectStyleComplexItem": {
            "version": 2, "TurnAroundDistance": float(g.end_overshoot_m),
            "CameraTriggerInTurnAround": False, "HoverAndCapture": False,
            "Refly90Degrees": False, "CameraShots": 0,
            "CameraCalc": {"version": 2, "CameraName": MANUAL_CAMERA,
                           "AdjustedFootprintSide": float(cov.lane_spacing_m or 1.0),
                           "AdjustedFootprintFrontal": float(cov.lane_spacing_m or 1.0),
                           "DistanceToSurface": float(h), "DistanceMode": 1},
            "VisualTransectPoints": _ll(track.path_xy_enu_m, mission),
            "Items": inner,
        },
    }
    last = track.path_xy_enu_m[-1]
    (lat_l, lon_l), = _ll([last], mission)
    land = _item(2 + len(inner), NAV_LAND, FRAME_GLOBAL_RELATIVE_ALT,
                 [0, 0, 0, math.nan, lat_l, lon_l, 0.0], altitude=0.0)
    field_poly = Polygon(f.boundary_enu_m)
    fence = field_poly.buffer(sf.geofence_margin_m, join_style="mitre")
    polygons = [{"version": 1, "inclusion": True,
                 "polygon": _ll(np.asarray(fence.exterior.coords)[:-1], mission)}]
    polygons += [{"version": 1, "inclusion": False, "polygon": _ll(hole, mission)}
                 for hole in f.holes_enu_m]
    circles = [{"version": 1, "inclusion": False,
                "circle": {"center": _ll([o.center_enu_m], mission)[0],
                           "radius": float(o.radius_m)}} for o in mission.obstacles]
    return {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": PX4_FIRMWARE, "vehicleType": QUADROTOR,
                    "cruiseSpeed": float(g.cruise_speed_m_s),
                    "hoverSpeed": float(g.cruise_speed_m_s), "globalPlanAltitudeMode": 1,
                    "plannedHomePosition": [home_lat, home_lon, round(home_alt, 3)],
                    "items": items + [survey, land]},
        "geoFence": {"version": 2, "polygons": polygons, "circles": circles},
        "rallyPoints": {"version": 2, "points": []},
    }


def _lon_lat(xy, mission: Mission) -> list[list[float]]:
    return [[b, a] for a, b in _ll(xy, mission)]


def _ring(xy, mission: Mission) -> list[list[float]]:
    r = _lon_lat(xy, mission)
    return r + [r[0]]


def geojson_plan(mission: Mission, plan) -> dict:
    """Build the GeoJSON FeatureCollection of field, geofence, obstacles, paths and spray lanes."""
    f = mission.field
    outer = Polygon(f.boundary_enu_m)
    ccw = shapely.geometry.polygon.orient(Polygon(f.boundary_enu_m, [list(h) for h in
                                                                    f.holes_enu_m]), 1.0)
    feats = [{"type": "Feature", "properties": {
        "role": "field", "name": mission.name, "area_m2": round(f.area_m2, 3),
        "sprayable_area_m2": round(f.sprayable_area_m2, 3),
        "source": None if f.source is None else f"{f.source.file} {f.source.feature}"},
        "geometry": {"type": "Polygon", "coordinates":
                     [_ring(np.asarray(ccw.exterior.coords)[:-1], mission)]
                     + [_ring(np.asarray(r.coords)[:-1], mission) for r in ccw.interiors]}}]
    fence = outer.buffer(mission.safety.geofence_margin_m, join_style="mitre")
    feats.append({"type": "Feature", "properties": {
        "role": "geofence", "margin_m": mission.safety.geofence_margin_m},
        "geometry": {"type": "Polygon",
                     "coordinates": [_ring(np.asarray(fence.exterior.coords)[:-1], mission)]}})
    for o in mission.obstacles:
        feats.append({"type": "Feature", "properties": {
            "role": "obstacle", "name": o.id, "radius_m": o.radius_m, "height_m": o.height_m},
            "geometry": {"type": "Point", "coordinates": _lon_lat([o.center_enu_m], mission)[0]}})
    for vid, tr in vehicle_tracks(mission, plan).items():
        feats.append({"type": "Feature", "properties": {
            "role": "path", "vehicle": vid, "length_m": round(float(np.sum(np.hypot(
                *np.diff(tr.path_xy_enu_m, axis=0).T))), 3)},
            "geometry": {"type": "LineString", "coordinates": _lon_lat(tr.path_xy_enu_m,
                                                                       mission)}})
        feats.append({"type": "Feature", "properties": {
            "role": "spray", "vehicle": vid, "length_m": round(float(sum(
                np.hypot(*(s[1] - s[0])) for s in tr.spray_xy_enu_m)), 3)},
            "geometry": {"type": "MultiLineString",
                         "coordinates": [_lon_lat(s, mission) for s in tr.spray_xy_enu_m]}})
    return {"type": "FeatureCollection", "name": f"{mission.name} plan", "features": feats}


def write_plan_files(mission: Mission, out_dir: str | Path, plan=None) -> list[Path]:
    """``<name>-<vehicle>.plan`` per vehicle and ``<name>-plan.geojson`` in ``out_dir``."""
    from companion.plan import build_flight_plan

    plan = plan or build_flight_plan(mission)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for v in mission.vehicles:
        p = out / f"{mission.name}-{v.id}.plan"
        p.write_text(json.dumps(qgc_plan(mission, plan, v.id), indent=2, allow_nan=False))
        paths.append(p)
    g = out / f"{mission.name}-plan.geojson"
    g.write_text(json.dumps(geojson_plan(mission, plan), indent=1, allow_nan=False))
    paths.append(g)
    return paths

