"""Coverage of any simple field polygon with holes: boustrophedon cells and lanes per cell.

The transits between cells stay inside the field and outside the holes.

:func:`plan_field_coverage` is the planner `companion.plan` calls:

1. Lane heading: the mission's ``guidance.lane_heading_deg``, or the candidate with the
   fewest turns (lanes + cells), then the shortest lanes.  Candidates are the directions of
   every boundary, hole and convex-hull edge: for a convex field the fewest lanes run
   parallel to a hull edge (the width perpendicular to the lanes is smallest there).
2. A field that every lane line meets once (no holes) is one cell and is planned by
   `companion.guidance.coverage.plan_coverage` exactly as before; any other field is split
   into boustrophedon cells (`companion.guidance.cells`).
3. Each cell gets evenly spaced lanes (formation band, swath and overlap as in
   `plan_coverage`), each lane running over the cell's extent within the band plus
   ``end_overshoot_m``, then trimmed so that no vehicle's track comes within
   ``hole_clearance_m`` of a hole.
4. Cells are visited greedily (the nearest lane-end corner next); between two cells the
   leader flies the shortest path (visibility graph, Dijkstra) through the region where
   every vehicle of the formation is inside the field and clear of the holes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import nearest_points

from companion.errors import MissionError
from companion.guidance.cells import Cell, boustrophedon_cells
from companion.guidance.coverage import (
    CoveragePlan,
    _clip_strip,
    _from_uv,
    _nearest_entry,
    _non_monotone_vertices,
    _to_uv,
    formation_band,
    lane_spacing_for,
    plan_coverage,
    serpentine_uv,
    validate_boundary,
)
from companion.mission.geometry import polygon_problem

__all__ = ["plan_field_coverage", "heading_candidates"]


@dataclass(frozen=True, slots=True)
class _Layout:
    theta: float
    band: tuple[float, float]
    spacing: float
    cells: list[Cell]
    lanes: list[tuple[list[float], list[list[float]]]]   # per cell: lanes_v, extents
    n_lanes: int
    lane_length_m: float
    single_cell: bool


def heading_candidates(field: Polygon, limit_deg: float = 0.5) -> list[float]:
    """Return the lane headings [rad, in [0, pi)] worth trying, longest edge first.

    They are every edge direction of the boundary, the holes and the convex hull, duplicates
    (within ``limit_deg``) removed.
    """
    rings = [field.exterior] + list(field.interiors) + [field.convex_hull.exterior]
    edges = []
    for r in rings:
        c = np.asarray(r.coords)
        d = np.diff(c, axis=0)
        for dx, dy in d:
            length = math.hypot(dx, dy)
            if length > 1e-9:
                edges.append((length, math.atan2(dy, dx) % math.pi))
    edges.sort(reverse=True)
    out: list[float] = []
    tol = math.radians(limit_deg)
    for _l, th in edges:
        if all(min(abs(th - o), math.pi - abs(th - o)) > tol for o in out):
            out.append(th)
    return out


def _to_uv_geom(geom, th: float):
    return affinity.rotate(geom, -th, origin=(0.0, 0.0), use_radians=True)


def _cell_lanes(cell: Cell, band, spacing, edge_overlap_m, end_overshoot_m):
    lo, hi = band
    v_first = cell.v_min - lo - edge_overlap_m
    v_last = cell.v_max - hi + edge_overlap_m
    if v_last <= v_first:
        lanes_v = [0.5 * (cell.v_min + cell.v_max) - 0.5 * (lo + hi)]
    else:
        n_gaps = max(1, math.ceil((v_last - v_first) / spacing - 1e-9))
        step = (v_last - v_first) / n_gaps
        lanes_v = [v_first + k * step for k in range(n_gaps + 1)]
    ring = np.asarray(cell.polygon_uv.exterior.coords)[:-1]
    lanes, extents = [], []
    for v in lanes_v:
        piece = _clip_strip(ring, v + lo, v + hi)
        if piece.shape[0] == 0:
            continue
        lanes.append(v)
        extents.append([float(piece[:, 0].min()) - end_overshoot_m,
                        float(piece[:, 0].max()) + end_overshoot_m])
    return lanes, extents


#: The cells are cut from the field simplified by this much [m]: a vertex nearly on the line
#: of its neighbours (1 mm off it) would otherwise start a sliver cell with lanes of its own.
SIMPLIFY_M = 0.01


def _layout(field: Polygon, th: float, offsets, swath, overlap, edge_overlap_m,
            end_overshoot_m, allow_single: bool) -> _Layout:
    band = formation_band(offsets, swath, th)
    spacing = lane_spacing_for(band, overlap)
    uv = _to_uv_geom(field.simplify(SIMPLIFY_M, preserve_topology=True), th)
    single = allow_single and not field.interiors and not _non_monotone_vertices(
        _to_uv(np.asarray(field.exterior.coords)[:-1], th))
    cells = boustrophedon_cells(uv)
    lanes = [_cell_lanes(c, band, spacing, edge_overlap_m, end_overshoot_m) for c in cells]
    n = sum(len(lv) for lv, _ in lanes)
    length = sum(e[1] - e[0] for _lv, ext in lanes for e in ext)
    return _Layout(th, band, spacing, cells, lanes, n, length, single)


def _intervals_minus(seg_u: tuple[float, float], v: float, no_fly) -> list[tuple[float, float]]:
    """Parts of the segment u in seg_u on the line v outside ``no_fly``."""
    line = LineString([(seg_u[0], v), (seg_u[1], v)])
    if no_fly is None or not line.intersects(no_fly):
        return [seg_u]
    rest = line.difference(no_fly)
    out = []
    for g in getattr(rest, "geoms", [rest]):
        if isinstance(g, LineString) and not g.is_empty and g.length > 1e-9:
            us = [x for x, _y in g.coords]
            out.append((min(us), max(us)))
    return sorted(out)


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]):
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi - lo > 1e-9:
                out.append((lo, hi))
    return out


def _trim_lane(v: float, ext: list[float], core_mid: float, offsets_uv, no_fly):
    """Return the lane's along-track range keeping every vehicle's track outside ``no_fly``.

    None if there is none.
    """
    allowed = [(ext[0], ext[1])]
    for a, c in offsets_uv:
        free = _intervals_minus((ext[0] + a, ext[1] + a), v + c, no_fly)
        allowed = _intersect(allowed, [(u0 - a, u1 - a) for u0, u1 in free])
        if not allowed:
            return None
    for lo, hi in allowed:
        if lo - 1e-9 <= core_mid <= hi + 1e-9:
            return [lo, hi]
    lo, hi = max(allowed, key=lambda p: p[1] - p[0])
    return [lo, hi]


class _FreeSpace:
    """Where the leader may fly a transit (lane frame): the visibility graph of a polygon."""

    def __init__(self, region) -> None:
        self.region = region
        polys = [region] if isinstance(region, Polygon) else list(getattr(region, "geoms", []))
        nodes = []
        for p in polys:
            for ring in [p.exterior] + list(p.interiors):
                nodes.extend(list(ring.coords)[:-1])
        self.nodes = np.array(nodes, dtype=float).reshape(-1, 2)
        self.test = region.buffer(1e-6)        # boundary segments count as inside
        shapely.prepare(self.test)
        n = len(self.nodes)
        iu, ju = np.triu_indices(n, 1)
        lines = shapely.linestrings(np.stack([self.nodes[iu], self.nodes[ju]], axis=1))
        ok = shapely.covers(self.test, lines) if n > 1 else np.zeros(0, bool)
        w = np.hypot(*(self.nodes[iu] - self.nodes[ju]).T)
        self.edges = (iu[ok], ju[ok], w[ok])

    def inside(self, p) -> bool:
        return bool(self.test.covers(Point(p)))

    def project(self, p) -> tuple[float, float]:
        if self.inside(p):
            return float(p[0]), float(p[1])
        q = nearest_points(self.region, Point(p))[0]
        return float(q.x), float(q.y)

    def path(self, a, b) -> list[tuple[float, float]] | None:
        """Shortest path a -> b inside the region (a, b inside), as the points in between."""
        if self.test.covers(LineString([a, b])):
            return []
        n = len(self.nodes)
        if n == 0:
            return None
        pts = np.vstack([self.nodes, [a, b]])
        ia, ib = n, n + 1
        extra_i, extra_j, extra_w = [], [], []
        for k, end in ((ia, a), (ib, b)):
            lines = shapely.linestrings(np.stack([np.repeat([end], n, axis=0), self.nodes],
                                                 axis=1))
            vis = np.flatnonzero(shapely.covers(self.test, lines))
            extra_i.extend([k] * len(vis))
            extra_j.extend(vis.tolist())
            extra_w.extend(np.hypot(*(self.nodes[vis] - np.asarray(end)).T).tolist())
        i0, j0, w0 = self.edges
        rows = np.concatenate([i0, j0, extra_i, extra_j])
        cols = np.concatenate([j0, i0, extra_j, extra_i])
        ws = np.concatenate([w0, w0, extra_w, extra_w])
        graph = csr_matrix((ws, (rows, cols)), shape=(n + 2, n + 2))
        dist, pred = dijkstra(graph, directed=False, indices=ia, return_predecessors=True)
        if not math.isfinite(dist[ib]):
            return None
        out, k = [], pred[ib]
        while k != ia and k >= 0:
            out.append(tuple(pts[k]))
            k = pred[k]
        return out[::-1]


def _free_regions(field_uv: Polygon, holes_uv, offsets_uv, clearance: float):
    """Return the transit regions for the leader, strictest first.

    First: every vehicle inside the field and clear of the holes; then: the leader inside the
    field, every vehicle clear of the holes.
    """
    no_fly = shapely.union_all([h.buffer(clearance, join_style="mitre") for h in holes_uv]) \
        if holes_uv else None
    shifted_no_fly = None
    if no_fly is not None:
        shifted_no_fly = shapely.union_all([affinity.translate(no_fly, -a, -c)
                                            for a, c in offsets_uv])
    every_inside = field_uv
    for a, c in offsets_uv:
        every_inside = every_inside.intersection(affinity.translate(field_uv, -a, -c))
    out = []
    for base in (every_inside, field_uv):
        region = base if shifted_no_fly is None else base.difference(shifted_no_fly)
        if not region.is_empty:
            out.append(region)
    return no_fly, out


def plan_field_coverage(boundary_enu_m, holes_enu_m=(), *, offsets_xy_enu_m,
                        swath_width_m: float, lane_overlap_m: float, lane_direction=None,
                        edge_overlap_m: float = 0.1, end_overshoot_m: float = 0.3,
                        hole_clearance_m: float = 0.3, start_xy_enu_m=None,
                        key_path: str = "field.boundary_enu_m") -> CoveragePlan:
    """Coverage plan of the leader's slot over any simple field polygon with holes.

    ``offsets_xy_enu_m``: every vehicle's offset from the leader (followers'; the leader's
    (0, 0) is added); ``lane_direction``: theta [rad; ENU] or None (fewest turns).
    ``start_xy_enu_m``: where the leader starts (the plan begins at the nearest lane end).
    """
    pts = validate_boundary(boundary_enu_m, key_path)
    holes = []
    for k, h in enumerate(holes_enu_m):
        ring = np.asarray(h, dtype=float).reshape(-1, 2)
        problem = polygon_problem([tuple(p) for p in ring.tolist()])
        if problem is not None:
            raise MissionError(key_path, f"hole {k + 1}: {problem}")
        holes.append(ring)
    field = Polygon(pts, holes)
    if not field.is_valid:
        raise MissionError(key_path, f"field with holes is not valid: "
                                     f"{shapely.is_valid_reason(field)}")
    offsets = [(0.0, 0.0)] + [(float(o[0]), float(o[1])) for o in offsets_xy_enu_m]
    common = (offsets, swath_width_m, lane_overlap_m, edge_overlap_m, end_overshoot_m)
    if lane_direction is not None:
        best = _layout(field, float(lane_direction), *common, allow_single=True)
    else:
        layouts = [_layout(field, th, *common, allow_single=True)
                   for th in heading_candidates(field)]
        best = min(layouts, key=lambda L: (L.n_lanes + len(L.cells), L.lane_length_m))
    th = best.theta
    if best.single_cell:
        plan = plan_coverage(pts, best.spacing, band_m=best.band, lane_direction=th,
                             edge_overlap_m=edge_overlap_m, end_overshoot_m=end_overshoot_m,
                             key_path=key_path)
        return plan
    return _multi_cell_plan(field, pts, holes, best, offsets, hole_clearance_m,
                            start_xy_enu_m, swath_width_m)


def _multi_cell_plan(field: Polygon, pts, holes, layout: _Layout, offsets, clearance,
                     start_xy, swath_m: float) -> CoveragePlan:
    th = layout.theta
    field_uv = _to_uv_geom(field, th)
    holes_uv = [_to_uv_geom(Polygon(h), th) for h in holes]
    offsets_uv = [tuple(p) for p in _to_uv(np.asarray(offsets, float), th)]
    no_fly, regions = _free_regions(Polygon(field_uv.exterior), holes_uv, offsets_uv,
                                    clearance)
    warnings: list[str] = []
    cell_lanes = []
    for cell, (lanes_v, extents) in zip(layout.cells, layout.lanes):
        cu0, _, cu1, _ = cell.polygon_uv.bounds
        kept_v, kept_e = [], []
        for v, ext in zip(lanes_v, extents):
            trimmed = _trim_lane(v, ext, 0.5 * (cu0 + cu1), offsets_uv, no_fly)
            if trimmed is None or trimmed[1] - trimmed[0] < 1e-6:
                warnings.append(f"a lane at {v:.2f} m across cell {cell.index} lies within "
                                f"{clearance:g} m of a hole for some vehicle and was dropped")
                continue
            kept_v.append(v)
            kept_e.append(trimmed)
        if kept_v:
            cell_lanes.append((cell, kept_v, kept_e))
    if not cell_lanes:
        raise MissionError("field", "no lane of the field is clear of the holes")
    if holes:
        cell_lanes.extend(_repair_lanes(field_uv, cell_lanes, offsets_uv, no_fly, swath_m,
                                        layout.cells))
    spaces = [_FreeSpace(r) for r in regions]
    pos = None if start_xy is None else _to_uv(np.asarray(start_xy, float).reshape(1, 2), th)[0]
    wps: list = []
    kinds: list[str] = []
    lanes_all = []
    todo = list(range(len(cell_lanes)))
    while todo:
        ref = pos if pos is not None else np.array([cell_lanes[todo[0]][2][0][0],
                                                    cell_lanes[todo[0]][1][0]])
        choice = min(((_nearest_entry(cell_lanes[i][1], cell_lanes[i][2], ref), i)
                      for i in todo), key=lambda c: c[0][0])
        (_, rev, fwd), i = choice
        todo.remove(i)
        _cell, lanes_v, exts = cell_lanes[i]
        lanes_uv, cell_wps, cell_kinds = serpentine_uv(lanes_v, exts, rev, fwd)
        if wps:
            hop = _transit(spaces, tuple(wps[-1]), tuple(cell_wps[0]), warnings)
            for p in hop:
                wps.append(np.asarray(p, float))
                kinds.append("transit")
            kinds.append("transit")
        wps.extend(np.asarray(p, float) for p in cell_wps)
        kinds.extend(cell_kinds)
        lanes_all.extend(lanes_uv.tolist())
        pos = np.asarray(cell_wps[-1], float)
    wps, kinds = _reroute_blocked_turns(wps, kinds, offsets_uv, no_fly, spaces, warnings)
    wps_xy = _from_uv(np.array(wps), th)
    lanes_xy = _from_uv(np.array(lanes_all), th)
    cells_xy = tuple(_from_uv(np.asarray(c.polygon_uv.exterior.coords)[:-1], th)
                     for c in layout.cells)
    return CoveragePlan(
        waypoints_xy_enu_m=wps_xy, lanes_xy_enu_m=lanes_xy, lane_spacing_m=layout.spacing,
        lane_direction_rad=th, band_m=layout.band, boundary_enu_m=pts,
        area_m2=float(field.area), segment_kinds=tuple(kinds),
        holes_enu_m=tuple(np.asarray(h) for h in holes), cells_enu_m=cells_xy,
        warnings=tuple(warnings))


#: Gaps smaller than this [m^2] are not worth an extra lane.
MIN_GAP_M2 = 0.2
#: An extra lane runs this far [m] beyond its gap at both ends (accelerating to spray speed).
REPAIR_RUN_IN_M = 1.0


def _swept(lanes_v, extents, offsets_uv, half_swath):
    return [LineString([(e[0] + a, v + c), (e[1] + a, v + c)]).buffer(half_swath)
            for v, e in zip(lanes_v, extents) for a, c in offsets_uv]


def _repair_lanes(field_uv: Polygon, cell_lanes, offsets_uv, no_fly, swath_m, cells):
    """Extra single lanes over the gaps the cells' lanes leave next to the holes.

    With the formation rigid and the holes no-fly, the lanes of a cell beside a slanted hole
    edge stop where the first vehicle meets the hole's clearance, and the wedge between the
    edge and the cut line of the neighbouring cell stays unsprayed.  Each gap (largest first)
    gets the lane -- with one of the vehicles on the gap's mid line -- that sprays most of it
    while every vehicle stays clear of the holes.
    """
    half = 0.5 * swath_m
    covered = shapely.union_all([g for _c, lv, ex in cell_lanes
                                 for g in _swept(lv, ex, offsets_uv, half)])
    gaps = sorted((g for g in _polygons_of(field_uv.difference(covered))
                   if g.area >= MIN_GAP_M2), key=lambda g: -g.area)
    extra = []
    for gap in gaps:
        u0, v0, u1, v1 = gap.bounds
        mid = 0.5 * (u0 + u1)
        best = None
        for a, c in offsets_uv:
            for vt in (0.5 * (v0 + v1), v0 + 0.5 * half, v1 - 0.5 * half):
                v = vt - c
                ext = [u0 - a - REPAIR_RUN_IN_M, u1 - a + REPAIR_RUN_IN_M]
                trimmed = _trim_lane(v, ext, mid - a, offsets_uv, no_fly)
                if trimmed is None:
                    continue
                gain = shapely.union_all(_swept([v], [trimmed], offsets_uv, half)) \
                    .intersection(gap).area
                if best is None or gain > best[0]:
                    best = (gain, v, trimmed)
        if best is not None and best[0] >= 0.5 * MIN_GAP_M2:
            extra.append((cells[0], [best[1]], [best[2]]))
    return extra


def _polygons_of(geom) -> list[Polygon]:
    if geom.is_empty:
        return []
    return [geom] if isinstance(geom, Polygon) else [
        g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]


def _reroute_blocked_turns(wps, kinds, offsets_uv, no_fly, spaces, warnings):
    """Replace a turn that would sweep a vehicle into a hole's clearance by a transit path.

    A turn between two lanes at a slanted hole edge can do that (the lane ends are clear, the
    cross-track move between them need not be); such a turn is flown through the free region.
    """
    if no_fly is None:
        return wps, kinds
    inner = no_fly.buffer(-1e-6)
    shapely.prepare(inner)
    out_w, out_k = [wps[0]], []
    for k, kind in enumerate(kinds):
        a, b = wps[k], wps[k + 1]
        blocked = kind == "turn" and any(
            inner.intersects(LineString([(a[0] + du, a[1] + dv), (b[0] + du, b[1] + dv)]))
            for du, dv in offsets_uv)
        if blocked:
            for p in _transit(spaces, tuple(a), tuple(b), warnings):
                out_w.append(np.asarray(p, float))
                out_k.append("turn")
        out_w.append(b)
        out_k.append(kind)
    return out_w, out_k


def _transit(spaces: list[_FreeSpace], a, b, warnings: list[str]) -> list:
    """Return the points between lane end ``a`` and lane start ``b`` (lane frame).

    The path goes into the strictest free region that connects them, along its shortest path,
    and out again.
    """
    for space in spaces:
        pa, pb = space.project(a), space.project(b)
        inner = space.path(pa, pb)
        if inner is None:
            continue
        out: list = []
        for p in [pa] + inner + [pb]:
            if math.dist(p, out[-1] if out else a) > 1e-6 and math.dist(p, b) > 1e-6:
                out.append(p)
        return out
    warnings.append(f"no transit inside the field from {a} to {b}; flying it straight")
    return []
