"""Flight metrics computed only from the per-tick log (and the mission facts in MissionInfo).

Nothing here trusts a number the controller computed about itself: the formation error
(eq. 11) and the tracking error are recomputed from the logged positions and references
(``pos_enu_*``, ``ref_enu_*``) and the mission's graph, not read from the law's own
``form_err_*`` / ``slot_err_*``; clearances and separations from the logged positions and the
mission's obstacles, coverage from the logged tracks and the ``spraying`` flag.
Definitions: ``docs/metrics.md``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, is_dataclass
from typing import Any, Mapping

import numpy as np

from companion.obstacle import nearest_surface_distance_m
from companion.offboard.safety import MAX_LAG_PREDICTION_S
from companion.report.info import MissionInfo
from companion.report.log import COLUMN_NAMES, PHASES, REQUIRED_COLUMNS, LogArrays

TRANSIENT_S = 10.0
"""Default initial transient (MissionInfo.transient_s overrides it) excluded from formation /
tracking RMS, max and chattering [s]."""
SETTLE_BAND_M = 0.05
"""Settling band for the formation error [m]."""
AIRBORNE_Z_M = 0.5
"""Take-off is complete once every vehicle is at least this high at the same tick [m]."""
SAT_REL_TOL = 1e-3
"""A motor is 'at the limit' when thrust >= (1 - SAT_REL_TOL) * T_max."""

AXES = ("x", "y", "z")
CHATTER_CHANNELS = ("thrust_cmd_n", "roll_cmd_rad", "pitch_cmd_rad", "yaw_cmd_rad",
                    "torque_cmd_x_n_m", "torque_cmd_y_n_m", "torque_cmd_z_n_m")
_MOTORS = tuple(f"motor_thrust_{k}_n" for k in (1, 2, 3, 4))
_LANDED = "landed"
# rows whose setpoints the companion's law flew (not landed, not handed to PX4's Land mode)
_CONTROLLED = ("takeoff", "coverage", "landing")


# ---------------------------------------------------------------------------------------
# result types
@dataclass(frozen=True, slots=True)
class AxisStats:
    """Error statistics of one vehicle and axis [m]; settling time from log start [s]."""

    rms_m: float
    max_m: float
    settling_time_s: float  # inf if it never stays inside the band


@dataclass(frozen=True)
class Metrics:
    """All run metrics (see ``docs/metrics.md``); ``to_dict()`` is what summary.json holds."""

    n_rows: int
    t_start_s: float
    t_end_s: float
    t_airborne_s: float              # first tick with every vehicle above AIRBORNE_Z_M (or inf)
    mission_time_s: float            # log start -> all vehicles landed (or log end)
    mission_completed: bool          # every vehicle reached phase 'landed'
    transient_s: float
    formation: Mapping[str, Mapping[str, AxisStats]]   # vehicle -> axis -> eq. (11) error stats
    slot: Mapping[str, Mapping[str, AxisStats]]        # vehicle -> axis -> pos - ref stats
    leader_tracking_rms_m: float     # RMS of |pos - ref| (3-D norm) of the leader after transient
    leader_tracking_max_m: float
    leader_tracking_rms_axis_m: Mapping[str, float]
    min_obstacle_clearance_m: Mapping[str, float]     # vehicle -> min distance to obstacle surface
    min_separation_m: float
    min_separation_pair: tuple[str, str]
    min_separation_t_s: float
    coverage_fraction: float
    coverage_method: str
    max_tilt_rad: Mapping[str, float]
    max_motor_thrust_n: Mapping[str, float]
    min_motor_thrust_n: Mapping[str, float]
    max_thrust_cmd_n: Mapping[str, float]
    max_thrust_per_motor_n: float
    thrust_saturation_time_s: Mapping[str, float]
    motor_floor_time_s: Mapping[str, float]
    chattering_per_s: Mapping[str, Mapping[str, float]]  # vehicle -> channel -> TV per second
    nan_columns: tuple[str, ...]     # "vehicle:column" entries that failed the NaN check
    follower_ids: tuple[str, ...] = field(default=())
    # commanded tilt (setpoint roll/pitch) peak after lift-off, the clamp eq. (4) applies to it
    # and the time spent at that clamp: the flown peak (max_tilt_rad) is what the check judges
    max_tilt_cmd_rad: Mapping[str, float] = field(default_factory=dict)
    tilt_clamp_rad: float = math.nan
    tilt_clamp_time_s: Mapping[str, float] = field(default_factory=dict)
    # spraying per vehicle (the log's `spraying` column) and where it happened
    spray_on_time_s: Mapping[str, float] = field(default_factory=dict)
    spray_switches: Mapping[str, int] = field(default_factory=dict)   # times switched on
    sprayed_length_m: Mapping[str, float] = field(default_factory=dict)
    spray_outside_max_m: float = 0.0   # farthest sprayed sample outside field-minus-holes [m]
    hole_intrusion_max_m: float = 0.0  # deepest airborne sample inside a hole [m] (0: never)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready nested dict; non-finite floats become ``None``."""
        return _jsonable(asdict(self))


def _jsonable(x: Any) -> Any:
    if is_dataclass(x) and not isinstance(x, type):
        x = asdict(x)
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


# ---------------------------------------------------------------------------------------
# log access helpers
def _vehicle_rows(arrays: LogArrays, ids: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Vehicle id -> row indices sorted by time."""
    veh = np.asarray(arrays["vehicle"])
    t = np.asarray(arrays["t_s"])
    out = {}
    for vid in ids:
        idx = np.flatnonzero(veh == vid)
        if idx.size == 0:
            raise ValueError(f"vehicle {vid!r} has no rows in the log")
        out[vid] = idx[np.argsort(t[idx], kind="stable")]
    return out


@dataclass(frozen=True)
class Aligned:
    """Per-tick aligned view of the fleet.

    ``t_s (T,)``, ``pos (T,N,3)``, ``phase (T,N)``, ``vel (T,N,3)`` and ``state_lag_s (T,N)``
    (0 where the log has none).
    """

    t_s: np.ndarray
    pos_enu_m: np.ndarray
    phase: np.ndarray
    ids: tuple[str, ...]
    vel_enu_m_s: np.ndarray
    state_lag_s: np.ndarray


def align_fleet(arrays: LogArrays, ids: tuple[str, ...]) -> Aligned:
    """Put every vehicle on the first vehicle's time grid (exact if all share the ticks)."""
    rows = _vehicle_rows(arrays, ids)
    t_all = np.asarray(arrays["t_s"])
    phase_all = np.asarray(arrays["phase"])
    pos_all = np.stack([np.asarray(arrays[f"pos_enu_{a}_m"]) for a in AXES], axis=1)
    vel_all = np.stack([np.asarray(arrays.get(f"vel_enu_{a}_m_s", np.zeros(t_all.size)))
                        for a in AXES], axis=1)
    lag_all = np.nan_to_num(np.asarray(arrays.get("state_lag_s", np.zeros(t_all.size)),
                                       dtype=float), nan=0.0)
    t = t_all[rows[ids[0]]]
    pos = np.empty((t.size, len(ids), 3))
    vel = np.empty((t.size, len(ids), 3))
    lag = np.empty((t.size, len(ids)))
    phase = np.empty((t.size, len(ids)), dtype=phase_all.dtype)
    for k, vid in enumerate(ids):
        r = rows[vid]
        tv = t_all[r]
        if tv.size == t.size and np.array_equal(tv, t):
            pos[:, k] = pos_all[r]
            vel[:, k] = vel_all[r]
            lag[:, k] = lag_all[r]
            phase[:, k] = phase_all[r]
        else:
            for a in range(3):
                pos[:, k, a] = np.interp(t, tv, pos_all[r, a])
                vel[:, k, a] = np.interp(t, tv, vel_all[r, a])
            j = np.clip(np.searchsorted(tv, t, side="right") - 1, 0, tv.size - 1)
            phase[:, k] = phase_all[r][j]
            lag[:, k] = lag_all[r][j]
    return Aligned(t, pos, phase, ids, vel, lag)


def positions_at_tick_instant(al: Aligned) -> np.ndarray:
    """Return (T,N,3) positions of one instant per tick: each predicted over its state lag.

    After a telemetry gap the estimates come back one vehicle at a time, so for a tick or two
    one row holds a new position and another the one from before the gap; compared as they
    are, two vehicles 1.0 m apart measured 0.42 m (docs/reliability.md).  A row is moved along
    its logged velocity by its lag behind the tick's freshest row, at most
    ``MAX_LAG_PREDICTION_S``.
    """
    dt = np.nan_to_num(np.clip(al.state_lag_s, 0.0, MAX_LAG_PREDICTION_S), nan=0.0)
    vel = np.nan_to_num(al.vel_enu_m_s, nan=0.0)
    return al.pos_enu_m + vel * dt[:, :, None]


def airborne_time_s(al: Aligned) -> float:
    """First tick at which every vehicle is at least AIRBORNE_Z_M high (inf if never)."""
    ok = np.all(al.pos_enu_m[:, :, 2] >= AIRBORNE_Z_M, axis=1)
    i = np.flatnonzero(ok)
    return float(al.t_s[i[0]]) if i.size else math.inf


def _axis_stats(t: np.ndarray, e: np.ndarray, in_window: np.ndarray, t0: float) -> AxisStats:
    fin = np.isfinite(e)
    w = in_window & fin
    if not np.any(w):
        return AxisStats(math.nan, math.nan, math.nan)
    ew = e[w]
    rms = float(np.sqrt(np.mean(ew * ew)))
    mx = float(np.max(np.abs(ew)))
    viol = np.flatnonzero(fin & (np.abs(e) > SETTLE_BAND_M))
    if viol.size == 0:
        settle = 0.0
    elif viol[-1] + 1 >= t.size:
        settle = math.inf
    else:
        settle = float(t[viol[-1] + 1] - t0)
    return AxisStats(rms, mx, settle)


def reference_errors(arrays: LogArrays, info: MissionInfo,
                     rows: Mapping[str, np.ndarray] | None = None
                     ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Return every vehicle's ``(slot, formation)`` errors from the log, ``(M, 3)`` [m; ENU].

    The slot error is tracking, the formation error that of eq. (11), both on that vehicle's
    time-sorted rows.

    ``slot_i = pos_i - ref_i`` (``pos_enu_*`` minus ``ref_enu_*``).  Every reference is the
    leader's reference plus that vehicle's offset (slot, APF deflection, join and separation
    shift; the leader's offset is 0), so eq. (11) with offsets, ``e_i = sum_j w_ij ((pos_i -
    o_i) - (pos_j - o_j))``, is ``sum_j w_ij (slot_i - slot_j)`` with the graph weights of
    ``info.receive_weights``.  A neighbour's slot error is interpolated onto vehicle *i*'s
    ticks when they differ (logs whose vehicles have ticks of their own).  Leader, and a
    vehicle with a neighbour missing from ``rows``: NaN formation error.
    """
    rows = _vehicle_rows(arrays, info.vehicle_ids) if rows is None else rows
    t_all = np.asarray(arrays["t_s"], dtype=float)

    def cols(prefix: str, r: np.ndarray) -> np.ndarray:
        return np.column_stack([np.asarray(arrays[f"{prefix}_{ax}_m"], dtype=float)[r]
                                if f"{prefix}_{ax}_m" in arrays else np.full(r.size, np.nan)
                                for ax in AXES])

    slot = {vid: cols("pos_enu", r) - cols("ref_enu", r) for vid, r in rows.items()}
    form = {}
    for vid, r in rows.items():
        ti = t_all[r]
        e = np.full((r.size, 3), np.nan)
        row = info.receive_weights.get(vid, {})
        if vid != info.leader_id and row and all(src in rows for src in row):
            e = sum(row.values()) * slot[vid]
            for src, w in row.items():
                e = e - w * _on_times(ti, t_all[rows[src]], slot[src])
        form[vid] = e
    return slot, form


def _on_times(t: np.ndarray, ts: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Put samples ``v (M, 3)`` taken at ``ts`` on the times ``t`` (exact when equal)."""
    if ts.size == t.size and np.array_equal(ts, t):
        return v
    out = np.full((t.size, 3), np.nan)
    for a in range(3):
        ok = np.isfinite(v[:, a])
        if ok.any():
            out[:, a] = np.interp(t, ts[ok], v[ok, a])
    return out


def obstacle_clearance_m(pos_enu_m: np.ndarray, info: MissionInfo) -> np.ndarray:
    """Distance of each point ``(M,3)`` to the nearest obstacle cylinder surface [m].

    Negative inside a cylinder; ``inf`` without obstacles (`companion.obstacle`, the function
    the APF, the runner's safety check and the log's ``nearest_obstacle_m`` use).
    """
    return nearest_surface_distance_m(pos_enu_m, info.obstacles)


# ---------------------------------------------------------------------------------------
# coverage
@dataclass(frozen=True)
class CoverageRaster:
    """Coverage raster over the field bounding box [m; ENU].

    Cell (i, j) centre is ``(x0 + (j + 0.5) res, y0 + (i + 0.5) res)``.
    """

    covered: np.ndarray   # (ny, nx) bool: sprayed
    eligible: np.ndarray  # (ny, nx) bool: inside the field and outside every obstacle footprint
    x0_m: float
    y0_m: float
    resolution_m: float
    method: str = "report.raster"

    @property
    def fraction(self) -> float:
        """Sprayed eligible cells / eligible cells."""
        n = int(self.eligible.sum())
        return float((self.covered & self.eligible).sum() / n) if n else math.nan

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` for ``imshow(origin='lower')``."""
        ny, nx = self.covered.shape
        r = self.resolution_m
        return (self.x0_m, self.x0_m + nx * r, self.y0_m, self.y0_m + ny * r)


def spray_tracks(arrays: LogArrays, info: MissionInfo) -> list[np.ndarray]:
    """Return the xy polylines ``(M,2)`` of contiguous spraying stretches, over all vehicles."""
    rows = _vehicle_rows(arrays, info.vehicle_ids)
    x, y = np.asarray(arrays["pos_enu_x_m"]), np.asarray(arrays["pos_enu_y_m"])
    spr = np.asarray(arrays["spraying"])
    tracks = []
    for r in rows.values():
        on = np.nan_to_num(spr[r]) > 0.5
        if not on.any():
            continue
        edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        for s, e in zip(starts, stops):
            rr = r[s:e]
            tr = np.column_stack([x[rr], y[rr]])
            tracks.append(tr[np.all(np.isfinite(tr), axis=1)])
    return tracks


def _resample(track: np.ndarray, spacing_m: float) -> np.ndarray:
    if track.shape[0] < 2:
        return track
    # drop repeated points (hover) so the arclength is strictly increasing
    keep = np.concatenate([[True], np.any(np.diff(track, axis=0) != 0, axis=1)])
    track = track[keep]
    if track.shape[0] < 2:
        return track
    seg = np.hypot(*np.diff(track, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / spacing_m)) + 1)
    si = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(si, s, track[:, 0]), np.interp(si, s, track[:, 1])])


def coverage_raster(arrays: LogArrays, info: MissionInfo, resolution_m: float | None = None,
                    method: str = "auto") -> CoverageRaster:
    """Rasterize the sprayed area over the field polygon minus holes and obstacle footprints.

    A cell is sprayed when its centre lies within ``swath/2`` of a spraying track (a
    capsule around each contiguous spraying stretch).  ``method``: ``"guidance"`` uses
    ``companion.guidance.coverage.swath_coverage_map`` (exact segment distance, numba),
    ``"report"`` this module's KD-tree rasterizer (tracks resampled at half a cell, so the
    capsule is exact to ``resolution^2 / (16 swath)``), ``"auto"`` the former if importable.
    Both use the same definition; a test checks that they agree.
    """
    res = resolution_m if resolution_m else min(0.05, info.swath_width_m / 10.0)
    tracks = spray_tracks(arrays, info)
    if method in ("auto", "guidance"):
        try:
            from companion.guidance.coverage import swath_coverage_map
        except ImportError:
            if method == "guidance":
                raise
        else:
            discs = [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m) for o in info.obstacles]
            cm = swath_coverage_map(info.boundary_array, tracks, info.swath_width_m,
                                    exclude_discs=discs or None, cell_m=res,
                                    exclude_polygons=info.hole_arrays)
            return CoverageRaster(cm.covered, cm.field, cm.x0_m, cm.y0_m, cm.cell_m,
                                  "guidance.swath_coverage_map")
    elif method != "report":
        raise ValueError(f"method must be 'auto', 'guidance' or 'report', got {method!r}")
    return _report_raster(tracks, info, res)


def _report_raster(tracks: list[np.ndarray], info: MissionInfo, res: float) -> CoverageRaster:
    from matplotlib.path import Path as MplPath
    from scipy.spatial import cKDTree

    poly = info.boundary_array
    x0, y0 = poly.min(axis=0)
    x1, y1 = poly.max(axis=0)
    nx, ny = max(1, int(math.ceil((x1 - x0) / res))), max(1, int(math.ceil((y1 - y0) / res)))
    xc = x0 + (np.arange(nx) + 0.5) * res
    yc = y0 + (np.arange(ny) + 0.5) * res
    gx, gy = np.meshgrid(xc, yc)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    eligible = MplPath(poly).contains_points(pts)
    for ob in info.obstacles:
        eligible &= np.hypot(pts[:, 0] - ob.center_enu_m[0],
                             pts[:, 1] - ob.center_enu_m[1]) > ob.radius_m
    for hole in info.hole_arrays:
        eligible &= ~MplPath(hole).contains_points(pts)
    covered = np.zeros(pts.shape[0], dtype=bool)
    tracks = [_resample(tr, res / 2.0) for tr in tracks if tr.shape[0]]
    if tracks:
        tree = cKDTree(np.concatenate(tracks))
        d, _ = tree.query(pts, k=1, distance_upper_bound=info.swath_width_m / 2.0)
        covered = np.isfinite(d)
    return CoverageRaster(covered.reshape(ny, nx), eligible.reshape(ny, nx),
                          float(x0), float(y0), float(res), "report.raster")


# ---------------------------------------------------------------------------------------
# main entry
def compute_metrics(log_arrays: LogArrays, mission_info: MissionInfo) -> Metrics:
    """Compute every metric of ``docs/metrics.md`` from ``TickLog.to_arrays()`` output."""
    a = log_arrays
    info = mission_info
    missing = [c for c in ("t_s", "vehicle", "phase", "pos_enu_x_m") if c not in a]
    if missing:
        raise ValueError(f"log arrays lack columns {missing}")
    ids = info.vehicle_ids
    transient = float(info.transient_s)
    rows = _vehicle_rows(a, ids)
    t_all = np.asarray(a["t_s"], dtype=float)
    phase_all = np.asarray(a["phase"])
    t0, t_end = float(np.min(t_all)), float(np.max(t_all))
    al = align_fleet(a, ids)
    t_air = airborne_time_s(al)

    landed_all = np.all(al.phase == _LANDED, axis=1)
    # completed = all landed at some tick after take-off (not the pre-arm ground phase)
    after = landed_all & (al.t_s >= t_air)
    completed = bool(after.any())
    mission_time = (float(al.t_s[np.flatnonzero(after)[0]]) if completed else t_end) - t0

    def col(name: str, r: np.ndarray) -> np.ndarray:
        return np.asarray(a[name], dtype=float)[r] if name in a else np.full(r.size, np.nan)

    formation, slot, clearance, tilt = {}, {}, {}, {}
    tilt_cmd, clamp_t = {}, {}
    mmax, mmin, cmax, sat_t, floor_t, chatter = {}, {}, {}, {}, {}, {}
    t_max = info.max_thrust_per_motor_n
    slot_err, form_err = reference_errors(a, info, rows)
    for vid, r in rows.items():
        t = t_all[r]
        flying = np.isin(phase_all[r], _CONTROLLED)
        win = (t >= t0 + transient) & flying
        # statistics and settling over flying rows only: the landed tail is no control error
        tf, wf = t[flying], win[flying]
        formation[vid] = {ax: _axis_stats(tf, form_err[vid][flying, k], wf, t0)
                          for k, ax in enumerate(AXES)}
        slot[vid] = {ax: _axis_stats(tf, slot_err[vid][flying, k], wf, t0)
                     for k, ax in enumerate(AXES)}
        pos = np.column_stack([col(f"pos_enu_{ax}_m", r) for ax in AXES])
        air = t >= t_air
        clearance[vid] = (float(np.min(obstacle_clearance_m(pos[air], info))) if air.any()
                          else math.nan)
        cth = np.cos(col("roll_rad", r)) * np.cos(col("pitch_rad", r))
        tl = np.arccos(np.clip(cth[air], -1.0, 1.0))
        tilt[vid] = float(np.nanmax(tl)) if tl.size and np.isfinite(tl).any() else math.nan
        ccth = np.cos(col("roll_cmd_rad", r)) * np.cos(col("pitch_cmd_rad", r))
        ctl = np.arccos(np.clip(ccth[air & flying], -1.0, 1.0))   # commands that were sent
        tilt_cmd[vid] = (float(np.nanmax(ctl)) if ctl.size and np.isfinite(ctl).any()
                         else math.nan)
        dt_air = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        clamp_t[vid] = (float(np.count_nonzero(ctl >= info.tilt_clamp_rad - math.radians(0.05))
                              * dt_air) if math.isfinite(info.tilt_clamp_rad) else math.nan)
        motors = np.column_stack([col(m, r) for m in _MOTORS])
        mmax[vid] = float(np.nanmax(motors)) if np.isfinite(motors).any() else math.nan
        mmin[vid] = float(np.nanmin(motors)) if np.isfinite(motors).any() else math.nan
        tc = col("thrust_cmd_n", r)
        tcf = tc[flying]
        cmax[vid] = float(np.nanmax(tcf)) if np.isfinite(tcf).any() else math.nan
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        at_top = np.any(motors >= (1.0 - SAT_REL_TOL) * t_max, axis=1)
        clamped = (np.nan_to_num(col("thrust_clamped", r)) > 0.5) | (
            np.nan_to_num(tc) >= (1.0 - SAT_REL_TOL) * 4.0 * t_max)
        sat_t[vid] = float(np.count_nonzero((at_top | clamped) & flying) * dt)
        at_floor = np.any(motors <= SAT_REL_TOL * t_max, axis=1) & flying & (pos[:, 2] > 0.05)
        floor_t[vid] = float(np.count_nonzero(at_floor) * dt)
        chatter[vid] = _chattering(t, {c: col(c, r) for c in CHATTER_CHANNELS}, win)

    # leader tracking
    lr = rows[info.leader_id]
    lt = t_all[lr]
    lwin = (lt >= t0 + transient) & np.isin(phase_all[lr], _CONTROLLED)
    lerr = slot_err[info.leader_id][lwin]
    lerr = lerr[np.all(np.isfinite(lerr), axis=1)]
    if lerr.size:
        nrm = np.linalg.norm(lerr, axis=1)
        l_rms, l_max = float(np.sqrt(np.mean(nrm**2))), float(np.max(nrm))
        l_axis = {ax: float(np.sqrt(np.mean(lerr[:, k] ** 2))) for k, ax in enumerate(AXES)}
    else:
        l_rms = l_max = math.nan
        l_axis = {ax: math.nan for ax in AXES}

    # separation
    sep, pair, sep_t = math.inf, ("", ""), math.nan
    air_ticks = al.t_s >= t_air
    if len(ids) > 1 and air_ticks.any():
        P = positions_at_tick_instant(al)[air_ticks]
        for i in range(len(ids)):
            for j in range(i + 1, len(ids)):
                d = np.linalg.norm(P[:, i] - P[:, j], axis=1)
                k = int(np.argmin(d))
                if d[k] < sep:
                    sep, pair, sep_t = float(d[k]), (ids[i], ids[j]), float(al.t_s[air_ticks][k])

    cov, method = _coverage(a, info)
    spray = _spray_metrics(a, info, rows, t_air)
    return Metrics(
        n_rows=int(t_all.size), t_start_s=t0, t_end_s=t_end, t_airborne_s=t_air,
        mission_time_s=float(mission_time), mission_completed=completed,
        transient_s=transient, formation=formation, slot=slot,
        leader_tracking_rms_m=l_rms, leader_tracking_max_m=l_max,
        leader_tracking_rms_axis_m=l_axis, min_obstacle_clearance_m=clearance,
        min_separation_m=sep, min_separation_pair=pair, min_separation_t_s=sep_t,
        coverage_fraction=cov, coverage_method=method, max_tilt_rad=tilt,
        max_motor_thrust_n=mmax, min_motor_thrust_n=mmin, max_thrust_cmd_n=cmax,
        max_thrust_per_motor_n=t_max, thrust_saturation_time_s=sat_t,
        motor_floor_time_s=floor_t, chattering_per_s=chatter,
        nan_columns=tuple(nan_check(a, ids)), follower_ids=info.follower_ids,
        max_tilt_cmd_rad=tilt_cmd, tilt_clamp_rad=float(info.tilt_clamp_rad),
        tilt_clamp_time_s=clamp_t, **spray,
    )


def _spray_metrics(arrays: LogArrays, info: MissionInfo, rows, t_air: float) -> dict:
    """Compute the spray metrics: per vehicle on time, switches and sprayed track length.

    Also how far outside the sprayable area (field minus holes) a sprayed sample was, and how
    deep into a hole any vehicle flew.
    """
    import shapely
    from shapely.geometry import Polygon

    x, y = np.asarray(arrays["pos_enu_x_m"], float), np.asarray(arrays["pos_enu_y_m"], float)
    z = np.asarray(arrays["pos_enu_z_m"], float)
    t = np.asarray(arrays["t_s"], float)
    spr = np.nan_to_num(np.asarray(arrays["spraying"], float)) > 0.5
    holes = [Polygon(h) for h in info.hole_arrays]
    sprayable = Polygon(info.boundary_array, [h.exterior.coords for h in holes])
    on_t, switches, length = {}, {}, {}
    for vid, r in rows.items():
        on = spr[r]
        dt = float(np.median(np.diff(t[r]))) if r.size > 1 else 0.0
        on_t[vid] = float(np.count_nonzero(on) * dt)
        switches[vid] = int(np.count_nonzero(np.diff(on.astype(np.int8)) == 1) + int(on[:1].any()))
        both = on[1:] & on[:-1]
        length[vid] = float(np.sum(np.hypot(np.diff(x[r]), np.diff(y[r]))[both]))
    outside = 0.0
    fin = spr & np.isfinite(x) & np.isfinite(y)      # a NaN row is the nan check's business
    if fin.any():
        xs, ys = x[fin], y[fin]
        out = ~shapely.contains_xy(sprayable, xs, ys)
        if out.any():
            outside = float(np.max(shapely.distance(sprayable, shapely.points(xs[out],
                                                                              ys[out]))))
    depth = 0.0
    air = (t >= t_air) & np.isfinite(x) & np.isfinite(y) & (z > AIRBORNE_Z_M)
    for h in holes:
        inside = shapely.contains_xy(h, x[air], y[air])
        if inside.any():
            pts = shapely.points(x[air][inside], y[air][inside])
            depth = max(depth, float(np.max(shapely.distance(h.exterior, pts))))
    return {"spray_on_time_s": on_t, "spray_switches": switches, "sprayed_length_m": length,
            "spray_outside_max_m": outside, "hole_intrusion_max_m": depth}


def _coverage(arrays: LogArrays, info: MissionInfo) -> tuple[float, str]:
    r = coverage_raster(arrays, info)
    return r.fraction, r.method


def _chattering(t: np.ndarray, channels: dict[str, np.ndarray],
                win: np.ndarray) -> dict[str, float]:
    """Total variation per second of each channel over the window (yaw unwrapped)."""
    out = {}
    tw = t[win]
    span = float(tw[-1] - tw[0]) if tw.size > 1 else 0.0
    for name, u in channels.items():
        uw = u[win]
        if span <= 0 or not np.isfinite(uw).any():
            continue
        if name.startswith("yaw"):
            f = np.isfinite(uw)
            uw = uw.copy()
            uw[f] = np.unwrap(uw[f])
        du = np.abs(np.diff(uw))
        out[name] = float(np.nansum(du) / span)
    return out


def nan_check(arrays: LogArrays, ids: tuple[str, ...]) -> list[str]:
    """List ``"vehicle:column"`` for every column whose non-finite values are a defect.

    Those are every required column with a non-finite value, every column with an infinity,
    and every optional column that is NaN only part of the time.
    """
    rows = _vehicle_rows(arrays, ids)
    bad = []
    phase = np.asarray(arrays["phase"])
    for vid, r in rows.items():
        if not np.isin(phase[r], PHASES).all():
            bad.append(f"{vid}:phase")
    for name in COLUMN_NAMES:
        if name in ("vehicle", "phase") or name not in arrays:
            if name in REQUIRED_COLUMNS and name not in arrays:
                bad.append(f"*:{name}")
            continue
        v = np.asarray(arrays[name], dtype=float)
        for vid, r in rows.items():
            x = v[r]
            fin = np.isfinite(x)
            if fin.all():
                continue
            if (name in REQUIRED_COLUMNS or np.isinf(x).any() or fin.any()):
                bad.append(f"{vid}:{name}")
    return bad


# ---------------------------------------------------------------------------------------
# requirements
@dataclass(frozen=True, slots=True)
class Thresholds:
    """Pass limits (issue 8: the same limits for every inner loop, judged on what was flown).

    Formation RMS per follower and axis after the transient < 0.10 m and leader tracking RMS
    < 0.15 m (issue 2 had 0.05 / 0.08 m, met by the paper's idealised attitude AIFTSMC; issue 8
    sets them for PX4's inner loop, whose lag the position loop must live with); minimum
    vehicle-vehicle distance >= 0.7 m, obstacle-surface clearance >= 0.3 m, coverage >= 99 %;
    flown tilt (telemetry attitude, not the command) <= 15 deg.
    """

    min_obstacle_clearance_m: float = 0.3
    min_separation_m: float = 0.7
    min_coverage_fraction: float = 0.99
    # missions with a spray section: no sample sprayed farther outside the field (or inside a
    # hole) than one control period at 5 m/s; and no vehicle inside a hole (no-fly)
    max_spray_outside_m: float = 0.05
    max_hole_intrusion_m: float = 0.0
    max_formation_rms_m: float = 0.10
    max_leader_tracking_rms_m: float = 0.15
    max_tilt_rad: float = math.radians(15.0)


@dataclass(frozen=True, slots=True)
class Check:
    """One requirement: ``passed`` iff ``value <op> limit``."""

    name: str
    value: float
    limit: float
    passed: bool
    op: str = "<="
    unit: str = ""


def _chk(name: str, value: float, op: str, limit: float, unit: str) -> Check:
    v = float(value)
    ok = math.isfinite(v) or (op == ">=" and v == math.inf)
    if ok:
        ok = {"<": v < limit, "<=": v <= limit, ">=": v >= limit, "==": v == limit}[op]
    return Check(name, v, float(limit), bool(ok), op, unit)


def check_requirements(metrics: Metrics, thresholds: Thresholds = Thresholds(), *,
                       spray_gated: bool = False, has_holes: bool = False) -> list[Check]:
    """Evaluate the issue's requirements; the CLI exits non-zero if any fails.

    ``spray_gated`` (the mission has a spray section) adds the no-spraying-outside check,
    ``has_holes`` the no-fly check of the holes.
    """
    m, th = metrics, thresholds
    out = [_chk("mission_completed", 1.0 if m.mission_completed else 0.0, "==", 1.0, "")]
    for vid, c in m.min_obstacle_clearance_m.items():
        out.append(_chk(f"obstacle_clearance[{vid}]", c, ">=", th.min_obstacle_clearance_m, "m"))
    out.append(_chk("min_separation", m.min_separation_m, ">=", th.min_separation_m, "m"))
    out.append(_chk("coverage", 100 * m.coverage_fraction, ">=", 100 * th.min_coverage_fraction,
                    "%"))
    if spray_gated:
        out.append(_chk("spray_outside_field", m.spray_outside_max_m, "<=",
                        th.max_spray_outside_m, "m"))
    if has_holes:
        out.append(_chk("hole_intrusion", m.hole_intrusion_max_m, "<=",
                        th.max_hole_intrusion_m, "m"))
    for vid in m.follower_ids:
        for ax in AXES:
            out.append(_chk(f"formation_rms[{vid}.{ax}]", m.formation[vid][ax].rms_m, "<",
                            th.max_formation_rms_m, "m"))
    out.append(_chk("leader_tracking_rms", m.leader_tracking_rms_m, "<",
                    th.max_leader_tracking_rms_m, "m"))
    for vid, tl in m.max_tilt_rad.items():
        out.append(_chk(f"max_tilt[{vid}]", math.degrees(tl), "<=",
                        math.degrees(th.max_tilt_rad), "deg"))
    tmax = m.max_thrust_per_motor_n
    hi = max(m.max_motor_thrust_n.values(), default=math.nan)
    lo = min(m.min_motor_thrust_n.values(), default=math.nan)
    if math.isnan(hi):
        # MAVLink runs do not observe the motors: check the collective command instead.
        cmd = m.max_thrust_cmd_n
        chi = max(cmd.values(), default=math.nan) if isinstance(cmd, Mapping) else float(cmd)
        out.append(_chk("max_collective_thrust_cmd", chi, "<=", 4.0 * tmax * (1 + 1e-9), "N"))
    else:
        motor = _chk("max_motor_thrust", hi, "<=", tmax * (1 + 1e-9), "N")
        out.append(Check(motor.name, motor.value, tmax, motor.passed and lo >= -1e-9, "<=", "N"))
    out.append(_chk("nan_columns", len(m.nan_columns), "==", 0, "count"))
    return out


# ---------------------------------------------------------------------------------------
# run comparison
@dataclass(frozen=True, slots=True)
class ComparisonItem:
    """``rel_diff = |a - b| / scale``; passes iff ``rel_diff <= rel_tol``."""

    name: str
    a: float
    b: float
    scale: float
    rel_diff: float
    passed: bool


@dataclass(frozen=True)
class Comparison:
    """Result of :func:`compare_runs`."""

    items: tuple[ComparisonItem, ...]
    rel_tol: float
    time_shift_s: float  # t_b = t_a + time_shift_s after alignment

    @property
    def passed(self) -> bool:
        """True iff every item passed."""
        return all(i.passed for i in self.items)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return _jsonable({"rel_tol": self.rel_tol, "time_shift_s": self.time_shift_s,
                          "passed": self.passed, "items": [asdict(i) for i in self.items]})


def _item(name: str, a: float, b: float, scale: float, tol: float) -> ComparisonItem:
    diff = abs(a - b)
    if not (math.isfinite(a) and math.isfinite(b)):
        rel = 0.0 if a == b else math.inf
    else:
        rel = diff / scale if scale > 0 else (0.0 if diff == 0 else math.inf)
    return ComparisonItem(name, float(a), float(b), float(scale), float(rel), bool(rel <= tol))


def compare_runs(a: LogArrays, b: LogArrays, mission_info: MissionInfo, *, rel_tol: float = 0.05,
                 align: str = "airborne", thresholds: Thresholds = Thresholds()) -> Comparison:
    """Compare two runs of the same mission (e.g. 250 Hz vs 1 kHz control, in-process vs MAVLink).

    Time alignment: ``align="airborne"`` shifts run b so both reach "all vehicles above
    0.5 m" at the same instant (absorbs arming/offboard delays); ``"start"`` aligns the
    first log rows.  Items (see docs/metrics.md):

    - ``trajectory[<id>]``: RMS over the common time span of |p_a(t) - p_b(t)| (b linearly
      interpolated onto a's ticks), relative to the RMS distance of a's trajectory from its
      own mean position (the size of the flight).
    - scalar metrics: coverage, mission time, min separation, min clearance, max tilt,
      leader tracking RMS, worst follower formation RMS; relative to
      ``max(|a|, |b|, requirement limit)`` so that metrics that are tiny compared with
      their limit are not judged on noise.
    """
    info = mission_info
    ids = info.vehicle_ids
    ala, alb = align_fleet(a, ids), align_fleet(b, ids)
    if align == "airborne":
        shift = airborne_time_s(alb) - airborne_time_s(ala)
    elif align == "start":
        shift = float(alb.t_s[0] - ala.t_s[0])
    else:
        raise ValueError(f"align must be 'airborne' or 'start', got {align!r}")
    if not math.isfinite(shift):
        shift = float(alb.t_s[0] - ala.t_s[0])
    items = []
    tb = alb.t_s - shift
    common = (ala.t_s >= tb[0]) & (ala.t_s <= tb[-1])
    for k, vid in enumerate(ids):
        pa = ala.pos_enu_m[common, k]
        if pa.shape[0] < 2:
            items.append(_item(f"trajectory[{vid}]", math.nan, 0.0, 0.0, rel_tol))
            continue
        pb = np.column_stack([np.interp(ala.t_s[common], tb, alb.pos_enu_m[:, k, ax])
                              for ax in range(3)])
        rms_diff = float(np.sqrt(np.mean(np.sum((pa - pb) ** 2, axis=1))))
        size = float(np.sqrt(np.mean(np.sum((pa - pa.mean(axis=0)) ** 2, axis=1))))
        items.append(ComparisonItem(f"trajectory[{vid}]", rms_diff, 0.0, size,
                                    rms_diff / size if size > 0 else math.inf,
                                    bool(size > 0 and rms_diff / size <= rel_tol)))
    ma, mb = compute_metrics(a, info), compute_metrics(b, info)
    th = thresholds

    def worst_form(m: Metrics) -> float:
        v = [m.formation[f][ax].rms_m for f in m.follower_ids for ax in AXES]
        return max(v) if v else math.nan

    scalars = [
        ("coverage_fraction", ma.coverage_fraction, mb.coverage_fraction, 0.0),
        ("mission_time_s", ma.mission_time_s, mb.mission_time_s, 0.0),
        ("min_separation_m", ma.min_separation_m, mb.min_separation_m, th.min_separation_m),
        ("min_obstacle_clearance_m", min(ma.min_obstacle_clearance_m.values()),
         min(mb.min_obstacle_clearance_m.values()), th.min_obstacle_clearance_m),
        ("max_tilt_rad", max(ma.max_tilt_rad.values()), max(mb.max_tilt_rad.values()),
         th.max_tilt_rad),
        ("leader_tracking_rms_m", ma.leader_tracking_rms_m, mb.leader_tracking_rms_m,
         th.max_leader_tracking_rms_m),
        ("worst_formation_rms_m", worst_form(ma), worst_form(mb), th.max_formation_rms_m),
    ]
    for name, va, vb, floor in scalars:
        scale = max(abs(va), abs(vb), floor) if math.isfinite(va) and math.isfinite(vb) else 0.0
        items.append(_item(name, va, vb, scale, rel_tol))
    return Comparison(tuple(items), rel_tol, float(shift))
