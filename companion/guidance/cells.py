"""Boustrophedon cell decomposition of a polygon with holes, with shapely.

After Choset and Pignon, "Coverage path planning: the boustrophedon cellular decomposition",
1997.

In the lane frame (u along the lanes, v across them) a line v = const meets the field in one
or more intervals; the number changes only at vertices (Choset's IN / OUT events, where a
hole or a notch starts or ends).  The field is cut at every vertex's v into slabs, each slab
into its trapezoids (one per interval), and trapezoids of neighbouring slabs that continue
each other one-to-one (no split or merge at that v) are joined into a cell.  Every cell is
then monotone in v: every lane line meets it in a single interval, so a lawnmower covers it
without crossing a gap.  Cuts at vertices that are no event (collinear or nearly collinear
vertices, ordinary corners) are joined again, so they cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely.geometry import Polygon, box

__all__ = ["Cell", "boustrophedon_cells"]

#: v-values of vertices closer than this [m] are one cut (nearly collinear vertices).
SNAP_M = 1e-6


@dataclass(frozen=True, slots=True)
class Cell:
    """One cell in the lane frame: its polygon (u, v) and its v-range [m]."""

    polygon_uv: Polygon
    v_min: float
    v_max: float
    index: int


def _polygons(geom) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]


def _edge_interval(poly: Polygon, v: float, tol: float) -> tuple[float, float] | None:
    """u-interval of the polygon's vertices on the line v (its top or bottom edge)."""
    us = [x for x, y in poly.exterior.coords if abs(y - v) <= tol]
    if not us:
        return None
    return min(us), max(us)


def boustrophedon_cells(poly_uv: Polygon) -> list[Cell]:
    """Cells of ``poly_uv`` (a valid polygon with holes, in the lane frame), ordered by v."""
    if not poly_uv.is_valid or poly_uv.is_empty:
        raise ValueError(f"not a valid polygon: {shapely.is_valid_reason(poly_uv)}")
    rings = [poly_uv.exterior] + list(poly_uv.interiors)
    vs_all = sorted(y for r in rings for _x, y in r.coords)
    cuts: list[float] = []
    for v in vs_all:
        if not cuts or v - cuts[-1] > SNAP_M:
            cuts.append(v)
    u0, _v0, u1, _v1 = poly_uv.bounds
    scale = max(1.0, abs(u0), abs(u1), abs(cuts[0]), abs(cuts[-1]))
    tol = 1e-9 * scale + SNAP_M
    min_area = 1e-12 * scale * scale
    slabs: list[list[Polygon]] = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        piece = poly_uv.intersection(box(u0 - 1.0, a, u1 + 1.0, b))
        slabs.append([p for p in _polygons(piece) if p.area > min_area])
    # one-to-one continuation between neighbouring slabs
    parent: dict[tuple[int, int], tuple[int, int]] = {}

    def find(x):
        while parent.get(x, x) != x:
            x = parent[x]
        return x

    for k in range(len(slabs) - 1):
        v = cuts[k + 1]
        ups: dict[int, list[int]] = {i: [] for i in range(len(slabs[k]))}
        downs: dict[int, list[int]] = {j: [] for j in range(len(slabs[k + 1]))}
        for i, lower in enumerate(slabs[k]):
            top = _edge_interval(lower, v, tol)
            if top is None:
                continue
            for j, upper in enumerate(slabs[k + 1]):
                bottom = _edge_interval(upper, v, tol)
                if bottom is None:
                    continue
                if min(top[1], bottom[1]) - max(top[0], bottom[0]) > tol:
                    ups[i].append(j)
                    downs[j].append(i)
        for i, js in ups.items():
            if len(js) == 1 and len(downs[js[0]]) == 1:
                parent[find((k + 1, js[0]))] = find((k, i))
    groups: dict[tuple[int, int], list[Polygon]] = {}
    for k, parts in enumerate(slabs):
        for i, p in enumerate(parts):
            groups.setdefault(find((k, i)), []).append(p)
    cells = []
    for parts in groups.values():
        merged = shapely.union_all(parts)
        polys = _polygons(merged)
        if len(polys) != 1:      # pragma: no cover - chained trapezoids share full edges
            polys = sorted(polys, key=lambda g: -g.area)[:1]
        cell = shapely.Polygon(polys[0].exterior)     # no interiors inside a cell
        _, vmin, _, vmax = cell.bounds
        cells.append((vmin, cell.bounds[0], cell, vmax))
    cells.sort(key=lambda c: (c[0], c[1]))
    return [Cell(c[2], c[0], c[3], n) for n, c in enumerate(cells)]
