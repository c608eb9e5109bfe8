"""Time-parameterised leader path: take-off, transit, lawnmower coverage, landing.

The path is a chain of straight segments with a full stop at every corner, so position,
velocity *and* acceleration are continuous everywhere (both vanish at the corners, whatever
the change of direction).  Along a segment of length L the arc length follows a
rest-to-rest profile whose acceleration ramps are ``a(tau) = A sin^2(pi tau / T_a)``:
continuous acceleration, jerk bounded by ``pi A / T_a``, peak speed V (cruise or vertical
limit), ``T_a = max(2V/A, pi A / J)``; short segments lower V so that ``V T_a = L``.
A stop at every corner is what a spraying lawnmower does anyway at lane ends; it costs
about ``T_a`` per corner.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.guidance.coverage import CoveragePlan
from flightcore.jit import kernel

__all__ = ["Phase", "PathReference", "mission_path"]


@dataclass(frozen=True, slots=True)
class Phase:
    """A named time window of the path [s]: ``takeoff``, ``transit``, ``coverage``, ``landing``."""

    name: str
    t_start_s: float
    t_end_s: float


def _profile_time(length_m: float, v_max: float, a_max: float, j_max: float
                  ) -> tuple[float, float, float]:
    """(peak speed V, ramp time T_a, total time T) of a rest-to-rest segment."""
    if length_m <= 0.0:
        return 0.0, 0.0, 0.0
    t_j = math.pi * a_max / j_max          # shortest ramp the jerk bound allows
    v = v_max
    t_a = max(2.0 * v / a_max, t_j)
    if v * t_a > length_m:                 # no cruise: shrink the peak speed
        v = math.sqrt(length_m * a_max / 2.0)
        t_a = 2.0 * v / a_max
        if t_a < t_j:
            t_a = t_j
            v = length_m / t_a
    return v, t_a, t_a + length_m / v     # 2 ramps of T_a/2 * V each + cruise


@kernel
def path_sample(t_s, t0, seg, ends, lane, out):
    """Write the path's (x, y, z, vx, vy, vz, ax, ay, az) at ``t_s`` into ``out`` [m, s; ENU].

    ``t0``: segment start times; ``seg`` rows (p0 (3), u (3), L, V, T_a, T); ``ends``: start
    (3), end (3), duration, 2.0; held before 0 and after the duration.  The square of the
    ramp's sine is libm's ``pow(x, 2.0)`` (as Python's ``x ** 2`` computes it, which is not
    always ``x * x``): the exponent is read from ``ends[7]`` so that the compiler cannot turn
    it into a product, and the path stays the one it always was.
    """
    n = seg.shape[0]
    for k in range(9):
        out[k] = 0.0
    if t_s <= 0.0 or n == 0 or t_s >= ends[6]:
        e = 0 if (t_s <= 0.0 or n == 0) else 3
        for k in range(3):
            out[k] = ends[e + k]
        return
    k = np.searchsorted(t0, t_s, side="right") - 1
    px, py, pz = seg[k, 0], seg[k, 1], seg[k, 2]
    ux, uy, uz = seg[k, 3], seg[k, 4], seg[k, 5]
    length, v, t_a, dur = seg[k, 6], seg[k, 7], seg[k, 8], seg[k, 9]
    tau = t_s - t0[k]
    if v == 0.0:
        out[0] = px
        out[1] = py
        out[2] = pz
        return
    amp = 2.0 * v / t_a
    w = 2.0 * math.pi / t_a
    if tau < t_a:
        s = amp * (0.25 * tau * tau + (math.cos(w * tau) - 1.0) / (2.0 * w * w))
        sd = amp * (0.5 * tau - math.sin(w * tau) / (2.0 * w))
        sdd = amp * math.sin(0.5 * w * tau) ** ends[7]
    elif tau <= dur - t_a:
        s = 0.5 * v * t_a + v * (tau - t_a)
        sd = v
        sdd = 0.0
    else:
        r = dur - tau
        s = length - amp * (0.25 * r * r + (math.cos(w * r) - 1.0) / (2.0 * w * w))
        sd = amp * (0.5 * r - math.sin(w * r) / (2.0 * w))
        sdd = -amp * math.sin(0.5 * w * r) ** ends[7]
    out[0] = px + s * ux
    out[1] = py + s * uy
    out[2] = pz + s * uz
    out[3] = sd * ux
    out[4] = sd * uy
    out[5] = sd * uz
    out[6] = sdd * ux
    out[7] = sdd * uy
    out[8] = sdd * uz


@kernel
def path_on_lane(t_s, t0, seg, ends, lane):
    """Tell whether ``t_s`` falls in a segment tagged "lane" (arrays as `path_sample`)."""
    if t_s < 0.0 or t_s >= ends[6] or seg.shape[0] == 0:
        return False
    return lane[np.searchsorted(t0, t_s, side="right") - 1]


class PathReference:
    """Leader reference ``p(t), v(t), a(t)`` [m, m/s, m/s^2; ENU] through 3-D waypoints.

    Parameters
    ----------
    waypoints_enu_m : (N, 3) [m; ENU], N >= 1; repeated points are dropped.
    phases : (N-1,) phase name of each segment (default "path").
    cruise_speed_m_s, vertical_speed_m_s : speed limits of the horizontal and vertical
        components [m/s]; a segment's peak speed is the largest that respects both.
    max_accel_m_s2, max_jerk_m_s3 : along-path bounds.
    holds : optional {waypoint index: hold time [s]}: wait (still) at that waypoint.
    tags : optional (N-1,) label of each segment (e.g. the coverage plan's "lane" / "turn" /
        "transit"), read back with :meth:`tag_at`; holds get the tag "hold".
    """

    def __init__(self, waypoints_enu_m, phases=None, *, cruise_speed_m_s: float = 1.0,
                 vertical_speed_m_s: float = 0.5, max_accel_m_s2: float = 1.0,
                 max_jerk_m_s3: float = 2.0, holds: dict[int, float] | None = None,
                 tags=None) -> None:
        wp = np.asarray(waypoints_enu_m, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 3 or wp.shape[0] < 1 or not np.all(np.isfinite(wp)):
            raise ValueError(f"waypoints_enu_m must be a finite (N>=1, 3) array, got {wp.shape}")
        for name, v in (("cruise_speed_m_s", cruise_speed_m_s),
                        ("vertical_speed_m_s", vertical_speed_m_s),
                        ("max_accel_m_s2", max_accel_m_s2), ("max_jerk_m_s3", max_jerk_m_s3)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0, got {v}")
        names = list(phases) if phases is not None else ["path"] * (len(wp) - 1)
        if len(names) != len(wp) - 1:
            raise ValueError(f"phases needs {len(wp) - 1} names, got {len(names)}")
        tag_list = list(tags) if tags is not None else [""] * (len(wp) - 1)
        if len(tag_list) != len(wp) - 1:
            raise ValueError(f"tags needs {len(wp) - 1} labels, got {len(tag_list)}")
        holds = dict(holds or {})
        # segment table: t0, T, p0, u, V, Ta, L, phase (and a tag per segment)
        self._t0: list[float] = []
        self._seg: list[tuple] = []
        self._tags: list[str] = []
        t = 0.0

        def add(p0, u, length, v, t_a, dur, phase, tag=""):
            nonlocal t
            self._tags.append(tag)
            self._t0.append(float(t))
            self._seg.append((tuple(float(c) for c in p0), tuple(float(c) for c in u),
                              float(length), float(v), float(t_a), float(dur), phase))
            t += float(dur)

        for i in range(len(wp)):
            if i in holds and holds[i] > 0.0:
                hold_phase = names[i - 1] if i > 0 else (names[0] if names else "path")
                add(wp[i], (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, float(holds[i]), hold_phase, "hold")
            if i == len(wp) - 1:
                break
            d = wp[i + 1] - wp[i]
            length = float(np.linalg.norm(d))
            if length <= 1e-9:
                continue
            u = d / length
            hz = math.hypot(u[0], u[1])
            v_lim = min(cruise_speed_m_s / hz if hz > 1e-12 else math.inf,
                        vertical_speed_m_s / abs(u[2]) if abs(u[2]) > 1e-12 else math.inf)
            v, t_a, dur = _profile_time(length, v_lim, max_accel_m_s2, max_jerk_m_s3)
            add(wp[i], u, length, v, t_a, dur, names[i], tag_list[i])
        self.duration_s = t
        self._end = tuple(wp[-1])
        self._start = tuple(wp[0])
        self.waypoints_enu_m = wp
        ph: list[Phase] = []
        for t0, seg in zip(self._t0, self._seg):
            if ph and ph[-1].name == seg[6]:
                ph[-1] = Phase(seg[6], ph[-1].t_start_s, t0 + seg[5])
            else:
                ph.append(Phase(seg[6], t0, t0 + seg[5]))
        self.phases: tuple[Phase, ...] = tuple(ph)
        seg_rows = np.array([(*p0, *u, length, v, t_a, dur) for p0, u, length, v, t_a, dur, _
                             in self._seg], dtype=np.float64).reshape(-1, 10)
        self._arrays: Any = (np.array(self._t0, dtype=np.float64), seg_rows,
                        np.array([*self._start, *self._end, self.duration_s, 2.0]),
                        np.array([tag == "lane" for tag in self._tags], dtype=np.bool_))
        self._out = np.zeros(9)

    def phase(self, name: str) -> Phase:
        """Return the (first) phase called ``name``; KeyError if absent."""
        for p in self.phases:
            if p.name == name:
                return p
        raise KeyError(f"no phase {name!r}; have {[p.name for p in self.phases]}")

    def phase_at(self, t_s: float) -> str:
        """Name of the phase at ``t_s`` ("done" after the end, "start" before 0)."""
        if t_s < 0.0:
            return "start"
        if t_s >= self.duration_s:
            return "done"
        k = bisect.bisect_right(self._t0, t_s) - 1
        return self._seg[k][6]

    def tag_at(self, t_s: float) -> str:
        """Tag of the segment flown at ``t_s`` ("" outside the path or untagged)."""
        if t_s < 0.0 or t_s >= self.duration_s or not self._seg:
            return ""
        return self._tags[bisect.bisect_right(self._t0, t_s) - 1]

    def sample_tuple(self, t_s: float) -> tuple[float, ...]:
        """Return (x, y, z, vx, vy, vz, ax, ay, az) at ``t_s`` as plain floats [m, s; ENU].

        The state is held before 0 and after ``duration_s`` (`path_sample`).
        """
        out = self._out
        t0, seg, ends, lane = self._arrays
        path_sample(float(t_s), t0, seg, ends, lane, out)
        return tuple(out.tolist())

    def kernel_arrays(self) -> Any:
        """Return the arrays `path_sample` and `path_on_lane` read (t0, segments, ends, lane)."""
        return self._arrays

    def on_lane(self, t_s: float) -> bool:
        """Tell whether ``t_s`` falls in a segment tagged "lane" (`path_on_lane`)."""
        t0, seg, ends, lane = self._arrays
        return bool(path_on_lane(float(t_s), t0, seg, ends, lane))

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos_enu_m, vel_enu_m_s, acc_enu_m_s2) at ``t_s``, each (3,)."""
        v = self.sample_tuple(float(t_s))
        return np.array(v[0:3]), np.array(v[3:6]), np.array(v[6:9])

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """(T, 9) rows [pos, vel, acc] for an array of times (for plots, metrics, tests)."""
        return np.array([self.sample_tuple(float(t)) for t in np.ravel(t_s)]).reshape(-1, 9)


def mission_path(plan: CoveragePlan, start_pos_enu_m, *, working_height_m: float = 2.0,
                 cruise_speed_m_s: float = 1.0, vertical_speed_m_s: float = 0.5,
                 max_accel_m_s2: float = 1.0, max_jerk_m_s3: float = 2.0,
                 hover_after_takeoff_s: float = 3.0, land_z_m: float = 0.0) -> PathReference:
    """Build the leader path from take-off through the lawnmower of ``plan`` to landing.

    Vertical take-off from ``start_pos_enu_m`` to ``working_height_m`` (then hover
    ``hover_after_takeoff_s`` so the followers can join), transit to the first lane, the
    lawnmower at working height, vertical descent to ``land_z_m`` at the end.

    Phases: ``takeoff`` (climb + hover), ``transit``, ``coverage``, ``landing``.
    """
    s = np.asarray(start_pos_enu_m, dtype=float).reshape(3)
    h = float(working_height_m)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"working_height_m must be > 0, got {working_height_m}")
    cov = [(float(p[0]), float(p[1]), h) for p in plan.waypoints_xy_enu_m]
    wps = [tuple(s), (s[0], s[1], h), cov[0]] + cov[1:] + [(cov[-1][0], cov[-1][1], land_z_m)]
    names = ["takeoff", "transit"] + ["coverage"] * (len(cov) - 1) + ["landing"]
    kinds = list(plan.segment_kinds) or ["lane"] * (len(cov) - 1)
    tags = ["takeoff", "transit"] + kinds + ["landing"]
    return PathReference(wps, names, cruise_speed_m_s=cruise_speed_m_s,
                         vertical_speed_m_s=vertical_speed_m_s, max_accel_m_s2=max_accel_m_s2,
                         max_jerk_m_s3=max_jerk_m_s3, holds={1: hover_after_takeoff_s},
                         tags=tags)
