"""Safety limits of an airborne vehicle and their geometry.

They are the geofence polygon (inside test and distance to its edges), altitude, tilt,
separation and obstacle clearance.  Checked by the flight driver
(:mod:`companion.offboard.runner`) every tick; a violation lands the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from companion.obstacle import Obstacle
from companion.offboard.state_estimate import VehicleStateEstimate


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits checked every tick for airborne vehicles; a violation lands the vehicle."""

    geofence_enu_m: tuple[tuple[float, float], ...] | None = None   # polygon, either orientation
    geofence_margin_m: float = 0.0
    max_altitude_m: float = math.inf
    max_tilt_rad: float = math.radians(60.0)
    min_separation_m: float = 0.0
    obstacles: tuple[Obstacle, ...] = ()
    min_obstacle_clearance_m: float = 0.0
    persist_s: float = 0.2          # a violation must last this long (filters telemetry spikes)


def _point_in_polygon(p, poly) -> bool:
    x, y = float(p[0]), float(p[1])
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < (x2 - x1) * (y - y1) / (y2 - y1) + x1:
            inside = not inside
    return inside


def _distance_to_polygon_edges(p, poly) -> float:
    px, py = float(p[0]), float(p[1])
    best = math.inf
    n = len(poly)
    for i in range(n):
        ax, ay = poly[i]
        bx, by = poly[(i + 1) % n]
        abx, aby = bx - ax, by - ay
        t = ((px - ax) * abx + (py - ay) * aby) / max(abx * abx + aby * aby, 1e-12)
        t = min(1.0, max(0.0, t))
        best = min(best, math.hypot(px - (ax + t * abx), py - (ay + t * aby)))
    return best


#: Longest gap between two estimates' times over which the older is predicted along its
#: velocity before they are compared (the metrics do the same, report.metrics; the
#: distributed separation layer predicts a silent peer as long: SILENT_PREDICTION_S).
MAX_LAG_PREDICTION_S = 1.0


def _separation_at_one_instant_m(a: VehicleStateEstimate, b: VehicleStateEstimate) -> float:
    """3-D distance of two vehicles, the older estimate predicted to the newer one's time.

    After a telemetry gap estimates come back one vehicle at a time: a fresh position and one
    from before the gap are not where the two vehicles are at one instant.
    """
    lag = min(abs(a.t_s - b.t_s), MAX_LAG_PREDICTION_S)
    (ax, ay, az), (bx, by, bz) = a.pos_enu_m, b.pos_enu_m
    if a.t_s < b.t_s:
        ax, ay, az = (float(p + v * lag) for p, v in zip(a.pos_enu_m, a.vel_enu_m_s))
    elif b.t_s < a.t_s:
        bx, by, bz = (float(p + v * lag) for p, v in zip(b.pos_enu_m, b.vel_enu_m_s))
    return math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)


def check_safety(limits: SafetyLimits, vehicle_id: str, state: VehicleStateEstimate,
                 others: Sequence[VehicleStateEstimate]) -> str | None:
    """Return the first violated limit of one airborne vehicle as a message, or None.

    Runs every tick for every airborne vehicle: plain float arithmetic, no small numpy ops.
    """
    px, py, pz = (float(c) for c in state.pos_enu_m)
    if limits.geofence_enu_m is not None:
        poly = limits.geofence_enu_m
        xy = (px, py)
        if not _point_in_polygon(xy, poly):
            d = _distance_to_polygon_edges(xy, poly)
            if d > limits.geofence_margin_m:
                return (f"{vehicle_id} left the geofence: {d:.2f} m outside the field polygon "
                        f"(margin {limits.geofence_margin_m:g} m) at "
                        f"({px:.1f}, {py:.1f}) m ENU")
    if pz > limits.max_altitude_m:
        return f"{vehicle_id} above the maximum altitude: {pz:.2f} m > {limits.max_altitude_m:g} m"
    roll, pitch = float(state.euler_rad[0]), float(state.euler_rad[1])
    tilt = math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))
    if tilt > limits.max_tilt_rad:
        return (f"{vehicle_id} over the maximum tilt: {math.degrees(tilt):.1f} deg > "
                f"{math.degrees(limits.max_tilt_rad):g} deg")
    for other in others:
        d = _separation_at_one_instant_m(state, other)
        if d < limits.min_separation_m:
            return (f"{vehicle_id} below the minimum separation: {d:.2f} m from "
                    f"{other.vehicle_id} < {limits.min_separation_m:g} m")
    for obs in limits.obstacles:
        clearance = obs.surface_distance_m((px, py, pz))
        if clearance < limits.min_obstacle_clearance_m:
            return (f"{vehicle_id} below the minimum obstacle clearance: {clearance:.2f} m from "
                    f"obstacle at ({obs.center_enu_m[0]:g}, {obs.center_enu_m[1]:g}) < "
                    f"{limits.min_obstacle_clearance_m:g} m")
    return None
