"""Small, dependency-free 2-D polygon helpers for mission validation.

Exact orientation tests with a scale-relative tolerance; O(K^2) edge-pair check, which is
fine for field boundaries of tens to hundreds of vertices.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Pt = Sequence[float]

__all__ = ["polygon_problem", "segments_intersect", "point_in_polygon",
           "distance_outside_polygon", "signed_area"]


def signed_area(pts: Sequence[Pt]) -> float:
    """Shoelace area; > 0 for counter-clockwise vertices."""
    acc = 0.0
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        acc += x0 * y1 - x1 * y0
    return 0.5 * acc


def _orient(a: Pt, b: Pt, c: Pt, eps: float) -> int:
    v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    if v > eps:
        return 1
    if v < -eps:
        return -1
    return 0


def _on_segment(a: Pt, b: Pt, p: Pt, eps: float) -> bool:
    """Tell whether p (known collinear with a-b) lies within the segment's bounding box."""
    return (min(a[0], b[0]) - eps <= p[0] <= max(a[0], b[0]) + eps
            and min(a[1], b[1]) - eps <= p[1] <= max(a[1], b[1]) + eps)


def segments_intersect(a: Pt, b: Pt, c: Pt, d: Pt, eps: float = 1e-12) -> bool:
    """Tell whether closed segments a-b and c-d share at least one point (touching counts)."""
    o1, o2 = _orient(a, b, c, eps), _orient(a, b, d, eps)
    o3, o4 = _orient(c, d, a, eps), _orient(c, d, b, eps)
    if o1 != o2 and o3 != o4 and 0 not in (o1, o2, o3, o4):
        return True
    lin = math.sqrt(eps)
    return ((o1 == 0 and _on_segment(a, b, c, lin)) or (o2 == 0 and _on_segment(a, b, d, lin))
            or (o3 == 0 and _on_segment(c, d, a, lin)) or (o4 == 0 and _on_segment(c, d, b, lin)))


def _fmt_pt(p: Pt) -> str:
    return f"[{p[0]:g}, {p[1]:g}]"


def _edge(pts: Sequence[Pt], i: int) -> str:
    n = len(pts)
    return f"edge {i} ({_fmt_pt(pts[i])} -> {_fmt_pt(pts[(i + 1) % n])})"


def polygon_problem(pts: Sequence[Pt]) -> str | None:
    """Why ``pts`` is not a simple polygon with non-zero area, or ``None`` if it is.

    Edge ``i`` joins vertex ``i`` to vertex ``i+1`` (the last edge closes the ring).
    """
    n = len(pts)
    if n < 3:
        return f"needs at least 3 points (got {n})"
    scale = max(1.0, max(max(abs(p[0]), abs(p[1])) for p in pts))
    eps = 1e-12 * scale * scale
    for i in range(n):
        j = (i + 1) % n
        if math.dist(pts[i], pts[j]) <= 1e-9 * scale:
            if j == 0:
                return ("the last point repeats the first; the boundary closes by itself, "
                        f"leave the last point out (got {_fmt_pt(pts[i])} twice)")
            return (f"points {i} and {j} are the same, giving a zero-length edge "
                    f"(got {_fmt_pt(pts[i])})")
    area = signed_area(pts)
    if all(_orient(pts[0], pts[1], p, eps) == 0 for p in pts[2:]):
        return "all points lie on one line: the boundary encloses no area"
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        for j in range(i + 1, n):
            c, d = pts[j], pts[(j + 1) % n]
            adjacent_next = j == i + 1
            adjacent_wrap = i == 0 and j == n - 1
            if adjacent_next or adjacent_wrap:
                # they share one vertex; they only conflict if they fold back onto each other
                shared, p_other, q_other = (b, a, d) if adjacent_next else (a, b, c)
                if (_orient(shared, p_other, q_other, eps) == 0
                        and (_on_segment(shared, p_other, q_other, 0.0)
                             or _on_segment(shared, q_other, p_other, 0.0))):
                    return (f"self-intersecting: {_edge(pts, i)} folds back onto "
                            f"{_edge(pts, j)}")
                continue
            if segments_intersect(a, b, c, d, eps):
                return f"self-intersecting: {_edge(pts, i)} crosses {_edge(pts, j)}"
    if abs(area) <= 1e-9 * scale * scale:  # pragma: no cover - a simple polygon has area > 0
        return f"the boundary encloses no area (got area {area:g} m^2)"
    return None


def point_in_polygon(p: Pt, pts: Sequence[Pt]) -> bool:
    """Tell whether ``p`` is inside the polygon or on its boundary (even-odd rule)."""
    if distance_to_boundary(p, pts) <= 1e-9:
        return True
    x, y = p
    inside = False
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        if (y0 > y) != (y1 > y):
            x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if x_cross > x:
                inside = not inside
    return inside


def _dist_point_segment(p: Pt, a: Pt, b: Pt) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
    return math.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))


def distance_to_boundary(p: Pt, pts: Sequence[Pt]) -> float:
    n = len(pts)
    return min(_dist_point_segment(p, pts[i], pts[(i + 1) % n]) for i in range(n))


def distance_outside_polygon(p: Pt, pts: Sequence[Pt]) -> float:
    """0 inside (or on) the polygon, else the distance to its boundary [same unit as pts]."""
    return 0.0 if point_in_polygon(p, pts) else distance_to_boundary(p, pts)
