"""Boustrophedon (lawnmower) coverage of a field polygon for the leader's slot.

Also a raster swath-coverage measure.

Geometry.  Lanes are straight lines along the lane direction ``u`` (unit vector at angle
``theta`` from East, counter-clockwise); lanes are stacked along the cross-track axis
``v = e_z x u``.  One pass of the formation sprays the cross-track band ``[v_L + band_lo,
v_L + band_hi]`` around the leader's lane ``v_L`` (``band`` from `formation_band`: the
vehicles' cross-track offsets extended by half a swath).  Lanes are spaced evenly, no wider
than ``lane_spacing_m``, the outer bands overhang the field edge by ``edge_overlap_m``.
Each lane runs over the along-track extent of the field *within its whole band* (the polygon
clipped to the band strip), plus ``end_overshoot_m`` at both ends; consecutive lanes share
no turning coordinate when their lengths differ: the join first runs along the line of the
shorter lane, so the path never leaves the field's lane extents (no overflight of a notch).

Non-convex fields.  `plan_coverage` plans one piece: a field every lane line meets in one
interval ("monotone in the sweep direction", e.g. an L-shape swept along either side).  It
refuses any other field (U-shapes opening across the lanes, combs) with a `MissionError`
naming the offending vertices.  Missions are planned by
`companion.guidance.field_coverage.plan_field_coverage`, which calls this for a monotone
field without holes and otherwise decomposes the field into boustrophedon cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from numba import njit

from companion.errors import MissionError
from companion.mission.geometry import polygon_problem, signed_area

__all__ = ["CoveragePlan", "CoverageMap", "formation_band", "lane_spacing_for",
           "lane_direction_rad", "plan_coverage", "swath_coverage_map",
           "swath_coverage_fraction", "validate_boundary"]


@dataclass(frozen=True, slots=True)
class CoveragePlan:
    """Lawnmower plan for the leader's slot.

    Attributes
    ----------
    waypoints_xy_enu_m : (N, 2) [m; ENU] leader-slot polyline: lane 0 start, lane 0 end,
        [join corner], lane 1 start, lane 1 end, ... (joins are cross-track, with one extra
        along-track corner where neighbouring lanes differ in length).
    lanes_xy_enu_m : (n_lanes, 2, 2) [m; ENU] start and end point of each lane.
    lane_spacing_m : actual (even) spacing between lanes [m] (<= the requested maximum).
    lane_direction_rad : theta of the lane axis u [rad; ENU, from East, CCW].
    band_m : (lo, hi) cross-track band one pass sprays, relative to the leader [m].
    boundary_enu_m : (K, 2) validated boundary, counter-clockwise [m; ENU].
    area_m2 : field area [m^2].
    """

    waypoints_xy_enu_m: np.ndarray
    lanes_xy_enu_m: np.ndarray
    lane_spacing_m: float
    lane_direction_rad: float
    band_m: tuple[float, float]
    boundary_enu_m: np.ndarray
    area_m2: float
    # what each waypoint segment is: "lane" (a pass over the field: spray candidate), "turn"
    # (join between two lanes of a cell), "transit" (between cells, inside the field and
    # outside the holes)
    segment_kinds: tuple[str, ...] = ()
    holes_enu_m: tuple[np.ndarray, ...] = ()       # (M, 2) each [m; ENU]
    cells_enu_m: tuple[np.ndarray, ...] = ()       # boustrophedon cells, outer rings [m; ENU]
    warnings: tuple[str, ...] = ()

    @property
    def n_lanes(self) -> int:
        """Number of lanes."""
        return int(self.lanes_xy_enu_m.shape[0])

    @property
    def length_m(self) -> float:
        """Length of the polyline [m]."""
        d = np.diff(self.waypoints_xy_enu_m, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())


# --------------------------------------------------------------------------- helpers


def validate_boundary(boundary_enu_m, key_path: str = "field.boundary_enu_m") -> np.ndarray:
    """Return the boundary as a float (K, 2) counter-clockwise array or raise `MissionError`.

    Checks: shape (K, 2) with K >= 3, finite, no repeated point, non-zero area, not
    self-intersecting (messages name the vertices / edges, see `polygon_problem`).
    """
    try:
        pts = np.asarray(boundary_enu_m, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MissionError(key_path, f"must be a list of [x, y] points ({exc})") from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise MissionError(key_path, f"must be a list of [x, y] points, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        bad = [int(i) for i in np.nonzero(~np.all(np.isfinite(pts), axis=1))[0]]
        raise MissionError(key_path, f"non-finite coordinates at vertex index(es) {bad}")
    problem = polygon_problem([tuple(p) for p in pts.tolist()])
    if problem is not None:
        raise MissionError(key_path, problem)
    if signed_area(pts.tolist()) < 0.0:
        pts = pts[::-1].copy()
    return pts


def lane_direction_rad(lane_direction, boundary_enu_m=None) -> float:
    """Resolve a lane direction to an angle [rad from East, CCW].

    ``"x"`` -> 0, ``"y"`` -> pi/2, ``"longest_edge"`` -> direction of the longest boundary
    edge, a number -> itself [rad].
    """
    if isinstance(lane_direction, str):
        if lane_direction == "x":
            return 0.0
        if lane_direction == "y":
            return 0.5 * math.pi
        if lane_direction == "longest_edge":
            pts = np.asarray(boundary_enu_m, float)
            d = np.roll(pts, -1, axis=0) - pts
            k = int(np.argmax(np.hypot(d[:, 0], d[:, 1])))
            return math.atan2(d[k, 1], d[k, 0]) % math.pi
        raise ValueError(f"lane_direction must be 'x', 'y', 'longest_edge' or an angle in rad,"
                         f" got {lane_direction!r}")
    theta = float(lane_direction)
    if not math.isfinite(theta):
        raise ValueError(f"lane_direction must be finite, got {theta}")
    return theta


def formation_band(offsets_xy_enu_m: Iterable[Sequence[float]], swath_width_m: float,
                   lane_direction=0.0) -> tuple[float, float]:
    """Cross-track band (lo, hi) [m] one pass sprays, relative to the leader.

    ``offsets_xy_enu_m``: every vehicle's offset from the leader (the leader's own (0, 0)
    is always included); each vehicle sprays ``swath_width_m`` centred on itself.
    """
    if not (math.isfinite(swath_width_m) and swath_width_m > 0.0):
        raise ValueError(f"swath_width_m must be > 0, got {swath_width_m}")
    th = lane_direction_rad(lane_direction)
    s, c = math.sin(th), math.cos(th)
    vs = [0.0] + [-s * float(o[0]) + c * float(o[1]) for o in offsets_xy_enu_m]
    return min(vs) - 0.5 * swath_width_m, max(vs) + 0.5 * swath_width_m


def lane_spacing_for(band_m: tuple[float, float], overlap_m: float) -> float:
    """Maximum lane spacing: band width minus the overlap between neighbouring passes [m]."""
    w = band_m[1] - band_m[0]
    if not (0.0 <= overlap_m < w):
        raise ValueError(f"overlap_m must be in [0, band width {w:g}), got {overlap_m}")
    return w - overlap_m


def _to_uv(pts: np.ndarray, th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    return np.column_stack((c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1]))


def _from_uv(uv: np.ndarray, th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    return np.stack((c * uv[..., 0] - s * uv[..., 1], s * uv[..., 0] + c * uv[..., 1]), axis=-1)


def _non_monotone_vertices(uv: np.ndarray) -> list[int]:
    """Reflex vertices where a counter-clockwise boundary turns back in v.

    Empty iff every line v = const meets the polygon in a single interval (the boundary has
    one minimum and one maximum in v).  A turn-back at a reflex vertex (or a flat run of
    vertices) is where a lane line would leave and re-enter the field.
    """
    n = len(uv)
    d = np.roll(uv, -1, axis=0) - uv                # edge i: vertex i -> i+1
    scale = max(1.0, float(np.abs(uv).max()))
    sgn = np.where(d[:, 1] > 1e-12 * scale, 1, np.where(d[:, 1] < -1e-12 * scale, -1, 0))
    nz = [i for i in range(n) if sgn[i] != 0]
    turns = [(a, b) for a, b in zip(nz, nz[1:] + nz[:1]) if sgn[a] != sgn[b]]
    if len(turns) <= 2:
        return []
    bad = []
    for a, b in turns:
        flat = [k % n for k in range(a + 1, a + 1 + (b - a - 1) % n)]
        if flat:   # a flat run: reflex if it runs the "wrong" way for a CCW min / max
            du = float(sum(d[k, 0] for k in flat))
            reflex = du < 0.0 if sgn[a] < 0 else du > 0.0
        else:      # a sharp vertex: reflex if the turn is clockwise
            reflex = d[a, 0] * d[b, 1] - d[a, 1] * d[b, 0] < 0.0
        if reflex:
            k = (a + 1) % n
            while True:
                bad.append(k)
                if k == b:
                    break
                k = (k + 1) % n
    return sorted(bad)


def _clip_strip(uv: np.ndarray, v_lo: float, v_hi: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon to the strip v_lo <= v <= v_hi."""
    def clip(poly, keep, inter):
        out = []
        m = len(poly)
        for i in range(m):
            p, q = poly[i], poly[(i + 1) % m]
            kp, kq = keep(p), keep(q)
            if kp:
                out.append(p)
            if kp != kq:
                out.append(inter(p, q))
        return out

    def at(vc):
        def f(p, q):
            t = (vc - p[1]) / (q[1] - p[1])
            return (p[0] + t * (q[0] - p[0]), vc)
        return f

    poly = [tuple(p) for p in uv.tolist()]
    poly = clip(poly, lambda p: p[1] >= v_lo, at(v_lo))
    if poly:
        poly = clip(poly, lambda p: p[1] <= v_hi, at(v_hi))
    return np.array(poly, dtype=float).reshape(-1, 2)


# --------------------------------------------------------------------------- planner


def plan_coverage(boundary_enu_m, lane_spacing_m: float, *, band_m: tuple[float, float],
                  lane_direction="x", edge_overlap_m: float = 0.1,
                  end_overshoot_m: float = 0.3, start_xy_enu_m=None,
                  key_path: str = "field.boundary_enu_m") -> CoveragePlan:
    """Lawnmower polyline for the leader's slot so that the formation's band covers the field.

    Parameters
    ----------
    boundary_enu_m : (K, 2) [m; ENU] field polygon (validated, see `validate_boundary`).
    lane_spacing_m : maximum distance between neighbouring lanes [m], 0 < it <= band width
        (`lane_spacing_for`); the planner uses the largest even spacing not above it.
    band_m : (lo, hi) cross-track band of one pass relative to the leader (`formation_band`).
    lane_direction : ``"x"``, ``"y"``, ``"longest_edge"`` or theta [rad; ENU].
    edge_overlap_m : how far the outer bands overhang the field boundary [m] (>= 0).
    end_overshoot_m : lanes extend this far past the field at both ends [m] (>= 0).
    start_xy_enu_m : optional (2,) point; the plan starts at the lane-end corner nearest to it.
    key_path : YAML path used in the messages of boundary errors.

    Raises
    ------
    MissionError
        Invalid polygon, or a field that is not monotone in the sweep direction.
    ValueError
        Bad spacing / band / margins.
    """
    pts = validate_boundary(boundary_enu_m, key_path)
    lo, hi = float(band_m[0]), float(band_m[1])
    width = hi - lo
    if not (math.isfinite(lo) and math.isfinite(hi) and width > 0.0):
        raise ValueError(f"band_m must be (lo, hi) with hi > lo, got {band_m}")
    if not (math.isfinite(lane_spacing_m) and 0.0 < lane_spacing_m <= width + 1e-12):
        raise ValueError(f"lane_spacing_m must be in (0, band width {width:g}] (a wider "
                         f"spacing leaves unsprayed strips), got {lane_spacing_m}")
    for name, val in (("edge_overlap_m", edge_overlap_m), ("end_overshoot_m", end_overshoot_m)):
        if not (math.isfinite(val) and val >= 0.0):
            raise ValueError(f"{name} must be >= 0, got {val}")
    th = lane_direction_rad(lane_direction, pts)
    uv = _to_uv(pts, th)
    bad = _non_monotone_vertices(uv)
    if bad:
        raise MissionError(key_path, (
            f"non-convex field that lanes at {math.degrees(th):.1f} deg cannot sweep in one "
            f"piece: the boundary turns back across the lanes at vertex index(es) {bad}, so "
            f"some lane would cross a gap outside the field; split the field into parts that "
            f"every lane crosses once, or choose another lane direction (cell decomposition "
            f"is not implemented)"))
    v_min, v_max = float(uv[:, 1].min()), float(uv[:, 1].max())
    v_first = v_min - lo - edge_overlap_m
    v_last = v_max - hi + edge_overlap_m
    if v_last <= v_first:
        lanes_v = [0.5 * (v_min + v_max) - 0.5 * (lo + hi)]
        spacing = 0.0
    else:
        n_gaps = max(1, math.ceil((v_last - v_first) / lane_spacing_m - 1e-9))
        spacing = (v_last - v_first) / n_gaps
        lanes_v = [v_first + k * spacing for k in range(n_gaps + 1)]
    extents = []
    for v in lanes_v:
        piece = _clip_strip(uv, v + lo, v + hi)
        if piece.shape[0] == 0:  # pragma: no cover - bands always overlap the field
            raise MissionError(key_path, f"lane at v={v:.3f} m misses the field")
        extents.append([float(piece[:, 0].min()) - end_overshoot_m,
                        float(piece[:, 0].max()) + end_overshoot_m])
    rev, forward_first = False, True
    if start_xy_enu_m is not None:
        s_uv = _to_uv(np.asarray(start_xy_enu_m, float).reshape(1, 2), th)[0]
        _, rev, forward_first = _nearest_entry(lanes_v, extents, s_uv)
    lanes_uv, wps_uv, kinds = serpentine_uv(lanes_v, extents, rev, forward_first)
    lanes_xy = _from_uv(lanes_uv, th)
    wps = _from_uv(np.array(wps_uv), th)
    return CoveragePlan(waypoints_xy_enu_m=wps, lanes_xy_enu_m=lanes_xy,
                        lane_spacing_m=float(spacing), lane_direction_rad=th,
                        band_m=(lo, hi), boundary_enu_m=pts,
                        area_m2=float(abs(signed_area(pts.tolist()))),
                        segment_kinds=tuple(kinds))


def _nearest_entry(lanes_v, extents, s_uv) -> tuple[float, bool, bool]:
    """Find the lane-end corner nearest to the point ``s_uv`` (lane frame).

    Returns (distance, reversed lane order, first lane forward); the corner is on the first or
    last lane, either end.
    """
    cands = []
    for rev in (False, True):
        k0 = len(lanes_v) - 1 if rev else 0
        for fwd in (True, False):
            u0 = extents[k0][0] if fwd else extents[k0][1]
            cands.append((math.hypot(u0 - s_uv[0], lanes_v[k0] - s_uv[1]), rev, fwd))
    return min(cands)


def serpentine_uv(lanes_v, extents, rev: bool, forward_first: bool):
    """Build the boustrophedon through lanes at cross-track ``lanes_v`` (lane frame).

    Along-track ``extents`` are [u0, u1] each; lanes are in reversed order if ``rev``, the
    first lane run towards +u if ``forward_first``.  Returns (lanes (n, 2, 2), waypoints
    [(u, v)], segment kinds).
    """
    order = list(range(len(lanes_v)))
    if rev:
        order = order[::-1]
    dirs = [(forward_first if i % 2 == 0 else not forward_first) for i in range(len(order))]
    lane_rows: list[list[list[float]]] = []
    for i, k in enumerate(order):
        u0, u1 = extents[k]
        if not dirs[i]:
            u0, u1 = u1, u0
        lane_rows.append([[u0, lanes_v[k]], [u1, lanes_v[k]]])
    lanes_uv = np.array(lane_rows, dtype=float)
    # join lane i's end E to lane i+1's start S without leaving the field: if S lies further
    # out along-track, cross first and run out along lane i+1's line; if further in, run
    # back along lane i first.  Either way only already-planned (in-field) lines are reused.
    wps_uv = [lanes_uv[0, 0], lanes_uv[0, 1]]
    kinds = ["lane"]
    for i in range(len(lanes_uv) - 1):
        (ue, ve), (us, vs) = lanes_uv[i, 1], lanes_uv[i + 1, 0]
        outward = (us - ue) if dirs[i] else (ue - us)
        if outward > 1e-9:
            wps_uv.append(np.array([ue, vs]))
            kinds.append("turn")
        elif outward < -1e-9:
            wps_uv.append(np.array([us, ve]))
            kinds.append("turn")
        wps_uv.extend([lanes_uv[i + 1, 0], lanes_uv[i + 1, 1]])
        kinds.extend(["turn", "lane"])
    return lanes_uv, wps_uv, kinds


# --------------------------------------------------------------------------- coverage


@dataclass(frozen=True, slots=True)
class CoverageMap:
    """Raster result of `swath_coverage_map`.

    ``field`` / ``covered``: (ny, nx) bool masks on cells of ``cell_m`` whose centres are
    ``x0_m + (i + 0.5) cell_m``, ``y0_m + (j + 0.5) cell_m`` [m; ENU] (row j, column i);
    ``field`` excludes obstacle footprints; ``covered`` is within ``field``.
    """

    fraction: float
    field: np.ndarray
    covered: np.ndarray
    x0_m: float
    y0_m: float
    cell_m: float


@njit(cache=True)
def _mark_capsules(track: np.ndarray, radius: float, x0: float, y0: float, cell: float,
                   grid: np.ndarray) -> None:
    """Mark every cell whose centre is within ``radius`` of the polyline ``track`` (T, 2)."""
    ny, nx = grid.shape
    r2 = radius * radius
    for k in range(track.shape[0]):
        ax, ay = track[k, 0], track[k, 1]
        if k + 1 < track.shape[0]:
            bx, by = track[k + 1, 0], track[k + 1, 1]
        else:
            bx, by = ax, ay
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        i0 = max(0, int(math.floor((min(ax, bx) - radius - x0) / cell)))
        i1 = min(nx - 1, int(math.floor((max(ax, bx) + radius - x0) / cell)))
        j0 = max(0, int(math.floor((min(ay, by) - radius - y0) / cell)))
        j1 = min(ny - 1, int(math.floor((max(ay, by) + radius - y0) / cell)))
        for j in range(j0, j1 + 1):
            cy = y0 + (j + 0.5) * cell
            for i in range(i0, i1 + 1):
                if grid[j, i]:
                    continue
                cx = x0 + (i + 0.5) * cell
                t = 0.0
                if ll > 0.0:
                    t = ((cx - ax) * dx + (cy - ay) * dy) / ll
                    t = min(1.0, max(0.0, t))
                ex = cx - (ax + t * dx)
                ey = cy - (ay + t * dy)
                if ex * ex + ey * ey <= r2:
                    grid[j, i] = True


def _discs(exclude_discs) -> np.ndarray:
    if exclude_discs is None:
        return np.zeros((0, 3))
    rows = []
    for d in exclude_discs:
        if hasattr(d, "radius_m"):
            c = d.center_enu_m
            rows.append((float(c[0]), float(c[1]), float(d.radius_m)))
        else:
            cx, cy, r = (float(v) for v in d)
            rows.append((cx, cy, r))
    return np.array(rows, float).reshape(-1, 3)


def _inside_polygon(px: np.ndarray, py: np.ndarray, pts: np.ndarray) -> np.ndarray:
    inside = np.zeros(px.shape, dtype=bool)
    n = len(pts)
    for k in range(n):
        x1, y1 = pts[k]
        x2, y2 = pts[(k + 1) % n]
        cond = (y1 > py) != (y2 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
        inside ^= cond & (px < xc)
    return inside


def swath_coverage_map(boundary_enu_m, tracks_xy_enu_m, swath_width_m: float,
                       exclude_discs=None, cell_m: float = 0.05,
                       exclude_polygons=()) -> CoverageMap:
    """Rasterised swath coverage of a field.

    Parameters
    ----------
    boundary_enu_m : (K, 2) [m; ENU] field polygon.
    tracks_xy_enu_m : one (T, 2) array [m; ENU] per vehicle (or a single (T, 2) array),
        the spraying part of each track; consecutive samples are joined by straight segments.
    swath_width_m : spray width centred on the vehicle [m]: a cell counts as covered when
        its centre lies within ``swath_width_m / 2`` of a track.
    exclude_discs : obstacle footprints removed from the field: (M, 3) ``[cx, cy, r]`` rows
        or obstacles (:class:`companion.obstacle.Obstacle`).
    cell_m : raster cell size [m]; the error of the fraction is about perimeter*cell/area.
    exclude_polygons : holes of the field ((K, 2) rings [m; ENU]) removed from its area.
    """
    pts = validate_boundary(boundary_enu_m)
    if not (math.isfinite(swath_width_m) and swath_width_m > 0.0):
        raise ValueError(f"swath_width_m must be > 0, got {swath_width_m}")
    if not (math.isfinite(cell_m) and cell_m > 0.0):
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    x0, y0 = float(pts[:, 0].min()), float(pts[:, 1].min())
    nx = max(1, math.ceil((float(pts[:, 0].max()) - x0) / cell_m))
    ny = max(1, math.ceil((float(pts[:, 1].max()) - y0) / cell_m))
    cx = x0 + (np.arange(nx) + 0.5) * cell_m
    cy = y0 + (np.arange(ny) + 0.5) * cell_m
    gx, gy = np.meshgrid(cx, cy)
    field = _inside_polygon(gx, gy, pts)
    for dx, dy, r in _discs(exclude_discs):
        field &= (gx - dx) ** 2 + (gy - dy) ** 2 > r * r
    for hole in exclude_polygons:
        field &= ~_inside_polygon(gx, gy, np.asarray(hole, dtype=float))
    grid = np.zeros((ny, nx), dtype=np.bool_)
    if isinstance(tracks_xy_enu_m, np.ndarray) and tracks_xy_enu_m.ndim == 2:
        tracks_xy_enu_m = [tracks_xy_enu_m]
    for tr in tracks_xy_enu_m:
        tr = np.ascontiguousarray(np.asarray(tr, dtype=np.float64)[:, :2])
        tr = tr[np.all(np.isfinite(tr), axis=1)]
        if tr.shape[0]:
            _mark_capsules(tr, 0.5 * swath_width_m, x0, y0, cell_m, grid)
    covered = grid & field
    n_field = int(field.sum())
    frac = float(covered.sum()) / n_field if n_field else 0.0
    return CoverageMap(frac, field, covered, x0, y0, float(cell_m))


def swath_coverage_fraction(boundary_enu_m, tracks_xy_enu_m, swath_width_m: float,
                            exclude_discs=None, cell_m: float = 0.05,
                            exclude_polygons=()) -> float:
    """Return the covered fraction of the field area (obstacle footprints and holes excluded).

    See `swath_coverage_map`.
    """
    return swath_coverage_map(boundary_enu_m, tracks_xy_enu_m, swath_width_m,
                              exclude_discs, cell_m, exclude_polygons).fraction
