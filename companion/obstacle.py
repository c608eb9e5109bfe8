"""The one obstacle type of the companion and its one clearance function.

:class:`Obstacle` is a vertical cylinder standing on the ground.  The mission loader
(``obstacles:``, and the point obstacles of an imported field), the APF guidance, the coverage
planner, the runner's safety limits and the report all use it; nothing converts between
obstacle records.

:func:`cylinder_distance` is the one computation of the distance from a point to such a
cylinder's surface (3-D: side below the top, rim and top disc above it; negative inside).  The
APF kernels (`companion.guidance.apf`) and the tick recorder's ``nearest_obstacle_m``
(`companion.recording`) run it compiled; the metrics (:func:`nearest_surface_distance_m` over a
whole log) likewise; the runner's per-tick safety check calls :meth:`Obstacle.surface_distance_m`,
which runs the kernel's pure-Python original (``py_func``) on Python floats, so all four give the
same number for the same point (``tests/companion/test_obstacle_clearance.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from flightcore.jit import kernel


@kernel
def cylinder_distance(px: float, py: float, pz: float, cx: float, cy: float, r: float,
                      h: float) -> tuple[float, float, float, float]:
    """Signed distance to a solid vertical cylinder [0, h] x disc(r) and its unit gradient.

    Outside: the Euclidean distance to the surface (side below the top, rim or top disc
    above it), C1 there.  Inside: ``max(radial, vertical)`` (negative: the shallower of the
    two depths).  On the axis the radial direction is taken as +x.  ``h = inf`` (height
    unknown) makes it the distance to the infinite side.  The ground (z < 0) is not checked.
    """
    dx = px - cx
    dy = py - cy
    rxy = math.sqrt(dx * dx + dy * dy)
    if rxy > 1e-12:
        ux = dx / rxy
        uy = dy / rxy
    else:
        ux = 1.0
        uy = 0.0
    radial = rxy - r
    vertical = pz - h
    if vertical <= 0.0:
        if radial >= 0.0 or radial >= vertical:
            return radial, ux, uy, 0.0
        return vertical, 0.0, 0.0, 1.0
    if radial <= 0.0:
        return vertical, 0.0, 0.0, 1.0
    d = math.sqrt(radial * radial + vertical * vertical)
    return d, ux * radial / d, uy * radial / d, vertical / d


@kernel
def nearest_distance(px: float, py: float, pz: float, xyrh: np.ndarray) -> float:
    """Return the smallest :func:`cylinder_distance` from a point to ``xyrh``.

    ``xyrh``: ``(K, 4)`` rows ``(x, y, radius, height)`` [m; ENU]; ``inf`` when K = 0.
    """
    best = np.inf
    for k in range(xyrh.shape[0]):
        d = cylinder_distance(px, py, pz, xyrh[k, 0], xyrh[k, 1], xyrh[k, 2], xyrh[k, 3])[0]
        if d < best:
            best = d
    return best


@kernel
def _nearest_distances(points: np.ndarray, xyrh: np.ndarray, out: np.ndarray) -> None:
    for i in range(points.shape[0]):
        out[i] = nearest_distance(points[i, 0], points[i, 1], points[i, 2], xyrh)


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A vertical cylinder (tree, pole) on the ground, in the mission ENU frame.

    ``center_enu_m``: axis position (x, y) [m]; ``radius_m`` [m]; ``height_m``: top above
    the ground [m] (inf: unknown, as tall as it matters); ``influence_distance_m``: the APF
    influence distance rho0 from the surface [m] (0: not used by the APF, which rejects
    it); ``id``: the mission's name of it ("" when it has none).
    """

    center_enu_m: tuple[float, float]
    radius_m: float
    height_m: float = math.inf
    influence_distance_m: float = 0.0
    id: str = ""

    def surface_distance_m(self, pos_enu_m: Sequence[float]) -> float:
        """Return the signed distance of ``pos_enu_m`` (x, y, z) [m; ENU] to the surface.

        :func:`cylinder_distance` (its ``py_func``); negative inside.
        """
        return _cylinder_distance_py(float(pos_enu_m[0]), float(pos_enu_m[1]),
                                     float(pos_enu_m[2]), float(self.center_enu_m[0]),
                                     float(self.center_enu_m[1]), float(self.radius_m),
                                     float(self.height_m))[0]


_cylinder_distance_py = cylinder_distance.py_func


def xyrh_array(obstacles: Iterable[Obstacle]) -> np.ndarray:
    """Pack obstacles into the ``(K, 4)`` float64 rows ``(x, y, radius, height)`` of the kernels."""
    rows = [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m, o.height_m) for o in obstacles]
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def nearest_surface_distance_m(pos_enu_m: np.ndarray, obstacles: Iterable[Obstacle]
                               ) -> np.ndarray:
    """Return the distance of each point ``(M, 3)`` [m; ENU] to the nearest obstacle surface.

    [m]; negative inside a cylinder, ``inf`` without obstacles (compiled
    :func:`nearest_distance`).
    """
    pts = np.ascontiguousarray(pos_enu_m, dtype=np.float64).reshape(-1, 3)
    out = np.empty(pts.shape[0])
    _nearest_distances(pts, xyrh_array(obstacles), out)
    return out
