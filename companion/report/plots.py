"""PNG plots reproducing the paper's Figs. 4-11 plus a coverage map, from the log only.

Uses ``matplotlib.figure.Figure`` directly (Agg canvas, no pyplot, no global backend
switch, no display).  Lines are decimated to at most ``max_points`` samples per vehicle.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.figure import Figure

from companion.report.info import MissionInfo
from companion.report.log import LogArrays
from companion.report.metrics import coverage_raster, reference_errors

FIGURE_NAMES = (
    "fig04_3d_flight.png", "fig05_position.png", "fig06_velocity.png",
    "fig07_formation_error.png", "fig08_distances.png", "fig09_attitude.png",
    "fig10_control_inputs.png", "fig11_adaptive_gains.png", "coverage_map.png",
)
AXES = ("x", "y", "z")
_NUMERIC_SKIP = ("vehicle", "phase")
# derived (not logged) columns of _Data: errors recomputed from pos_enu_* and ref_enu_*
_TRACK_ERR, _FORM_ERR = "recomputed_slot_err_", "recomputed_form_err_"


class _Data:
    """Per-vehicle, time-sorted, decimated columns plus a common (leader) time grid."""

    def __init__(self, arrays: LogArrays, info: MissionInfo, max_points: int) -> None:
        self.info = info
        veh = np.asarray(arrays["vehicle"])
        t = np.asarray(arrays["t_s"], dtype=float)
        self.ids = tuple(v for v in info.vehicle_ids if np.any(veh == v))
        self.v: dict[str, dict[str, np.ndarray]] = {}
        rows = {}
        for vid in self.ids:
            idx = np.flatnonzero(veh == vid)
            rows[vid] = idx[np.argsort(t[idx], kind="stable")]
        # Fig. 7 draws the errors the metrics recompute from the logged states and references,
        # never the law's own form_err / slot_err columns (docs/metrics.md: nothing the
        # controller says about itself is trusted)
        slot_err, form_err = reference_errors(arrays, info, rows)
        for vid, idx_sorted in rows.items():
            stride = max(1, math.ceil(idx_sorted.size / max_points))
            idx = idx_sorted[::stride]
            self.v[vid] = {k: np.asarray(a)[idx] for k, a in arrays.items()}
            for k, a in enumerate(AXES):
                self.v[vid][f"{_TRACK_ERR}{a}_m"] = slot_err[vid][::stride, k]
                self.v[vid][f"{_FORM_ERR}{a}_m"] = form_err[vid][::stride, k]
        self.color = {vid: f"C{i % 10}" for i, vid in enumerate(self.ids)}
        self.leader = info.leader_id
        self.followers = tuple(v for v in self.ids if v != self.leader)

    def has(self, vid: str, col: str) -> bool:
        d = self.v[vid].get(col)
        return d is not None and bool(np.isfinite(d.astype(float)).any())

    def on_grid(self, vid: str, col: str, t_grid: np.ndarray) -> np.ndarray:
        d = self.v[vid]
        return np.interp(t_grid, d["t_s"], d[col].astype(float))

    def label(self, vid: str) -> str:
        return f"{vid} (leader)" if vid == self.leader else vid


def _finish(fig: Figure, axes, path: Path, dpi: int, title: str, xlabel: str = "t [s]") -> Path:
    for ax in np.atleast_1d(axes):
        ax.grid(True, alpha=0.35)
    np.atleast_1d(axes)[-1].set_xlabel(xlabel)
    fig.suptitle(title)
    fig.savefig(path, dpi=dpi)
    return path


def _legend(ax, **kw) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**{"loc": "upper right", **kw})


def _phase_lines(ax, info: MissionInfo) -> None:
    for tt in (info.takeoff_end_s, info.landing_start_s):
        if tt is not None:
            ax.axvline(tt, color="0.5", lw=0.8, ls=":")


def _time_series(d: _Data, path: Path, dpi: int, title: str, cols: list[tuple[str, str, str]],
                 ref_cols: list[str] | None = None, scale: float = 1.0,
                 vehicles: tuple[str, ...] | None = None) -> Path:
    """One subplot per (column, panel title, y label); optional dashed reference columns."""
    fig = Figure(figsize=(9, 2.4 * len(cols) + 0.6), layout="constrained")
    axs = fig.subplots(len(cols), 1, sharex=True, squeeze=False)[:, 0]
    for k, (col, panel, ylabel) in enumerate(cols):
        ax = axs[k]
        for vid in vehicles or d.ids:
            if not d.has(vid, col):
                continue
            dv = d.v[vid]
            ax.plot(dv["t_s"], dv[col] * scale, color=d.color[vid], lw=1.1, label=d.label(vid))
            if ref_cols and d.has(vid, ref_cols[k]):
                ax.plot(dv["t_s"], dv[ref_cols[k]] * scale, color=d.color[vid], lw=0.9, ls="--",
                        alpha=0.8, label=f"{vid} reference")
        ax.set_title(panel, loc="left", fontsize=10)
        ax.set_ylabel(ylabel)
        _phase_lines(ax, d.info)
        _legend(ax, fontsize=7, ncol=3)
    return _finish(fig, axs, path, dpi, title)


def plot_3d_flight(d: _Data, path: Path, dpi: int) -> Path:
    """Fig. 4: 3-D tracks over the field polygon, obstacles as cylinders."""
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)

    fig = Figure(figsize=(9, 7), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    poly = d.info.boundary_array
    closed = np.vstack([poly, poly[:1]])
    ax.plot(closed[:, 0], closed[:, 1], np.zeros(len(closed)), color="green", lw=1.5,
            label="field boundary")
    zmax = max(float(np.nanmax(d.v[v]["pos_enu_z_m"])) for v in d.ids) if d.ids else 1.0
    th = np.linspace(0, 2 * np.pi, 25)
    for k, ob in enumerate(d.info.obstacles):
        h = ob.height_m if math.isfinite(ob.height_m) else 1.2 * max(zmax, 1.0)
        X = ob.center_enu_m[0] + ob.radius_m * np.cos(th)[None, :].repeat(2, 0)
        Y = ob.center_enu_m[1] + ob.radius_m * np.sin(th)[None, :].repeat(2, 0)
        Z = np.array([[0.0], [h]]).repeat(th.size, 1)
        ax.plot_surface(X, Y, Z, color="0.45", alpha=0.35, linewidth=0,
                        label="obstacle" if k == 0 else None)
    for vid in d.ids:
        dv = d.v[vid]
        ax.plot(dv["pos_enu_x_m"], dv["pos_enu_y_m"], dv["pos_enu_z_m"], color=d.color[vid],
                lw=1.2, label=d.label(vid))
        ax.scatter(dv["pos_enu_x_m"][:1], dv["pos_enu_y_m"][:1], dv["pos_enu_z_m"][:1],
                   color=d.color[vid], marker="o", s=20)
    ax.set_xlabel("x (East) [m]")
    ax.set_ylabel("y (North) [m]")
    ax.set_zlabel("z (Up) [m]")
    allx = np.concatenate([poly[:, 0]] + [d.v[v]["pos_enu_x_m"] for v in d.ids])
    ally = np.concatenate([poly[:, 1]] + [d.v[v]["pos_enu_y_m"] for v in d.ids])
    lo = np.array([np.nanmin(allx), np.nanmin(ally)])
    hi = np.array([np.nanmax(allx), np.nanmax(ally)])
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0.0, 1.2 * max(zmax, 1.0))
    span = np.maximum(hi - lo, 1e-3)
    ax.set_box_aspect((span[0], span[1], max(0.25 * max(span), 1.2 * zmax)))
    ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("Fig. 4 - 3-D formation flight over the field (ENU)")
    fig.savefig(path, dpi=dpi)
    return path


def plot_distances(d: _Data, path: Path, dpi: int) -> Path:
    """Fig. 8: a) distances between followers, b) leader-follower distances (dashed: desired)."""
    fig = Figure(figsize=(9, 5.6), layout="constrained")
    axs = fig.subplots(2, 1, sharex=True)
    if d.leader in d.v:
        tg = d.v[d.leader]["t_s"]
        pos = {v: np.column_stack([d.on_grid(v, f"pos_enu_{a}_m", tg) for a in AXES])
               for v in d.ids}
        ref = {v: np.column_stack([d.on_grid(v, f"ref_enu_{a}_m", tg) for a in AXES])
               for v in d.ids if all(d.has(v, f"ref_enu_{a}_m") for a in AXES)}
        fol = d.followers
        pairs_a = [(fol[i], fol[j]) for i in range(len(fol)) for j in range(i + 1, len(fol))]
        pairs_b = [(d.leader, f) for f in fol]
        for ax, pairs, panel in ((axs[0], pairs_a, "a) between followers"),
                                 (axs[1], pairs_b, "b) between leader and followers")):
            for k, (i, j) in enumerate(pairs):
                c = f"C{k % 10}"
                ax.plot(tg, np.linalg.norm(pos[i] - pos[j], axis=1), color=c, lw=1.1,
                        label=f"|{i} - {j}|")
                if i in ref and j in ref:
                    ax.plot(tg, np.linalg.norm(ref[i] - ref[j], axis=1), color=c, ls="--",
                            lw=0.9, label=f"desired |{i} - {j}|")
            ax.set_title(panel, loc="left", fontsize=10)
            ax.set_ylabel("distance [m]")
            _phase_lines(ax, d.info)
            _legend(ax, fontsize=7, ncol=2)
    return _finish(fig, axs, path, dpi, "Fig. 8 - distances between quadrotors")


def plot_control_inputs(d: _Data, path: Path, dpi: int) -> Path:
    """Fig. 10: a) thrust, b-d) roll/pitch/yaw torques (or angle commands if no torques)."""
    use_torque = any(d.has(v, "torque_cmd_x_n_m") for v in d.ids)
    if use_torque:
        att = [(f"torque_cmd_{a}_n_m", f"{p}) {n} torque u_{s}", "torque [N m]")
               for a, p, n, s in zip(AXES, "bcd", ("roll", "pitch", "yaw"),
                                     ("phi", "theta", "psi"))]
        scale_note = ""
    else:
        att = [(f"{n}_cmd_rad", f"{p}) {n} command", "angle [rad]")
               for p, n in zip("bcd", ("roll", "pitch", "yaw"))]
        scale_note = " (attitude commands; no torque logged)"
    cols = [("thrust_cmd_n", "a) collective thrust u_z", "thrust [N]")] + att
    return _time_series(d, path, dpi, "Fig. 10 - control inputs" + scale_note, cols)


def plot_gains(d: _Data, path: Path, dpi: int) -> Path:
    """Fig. 11: adaptive gains k1 (solid) and k2 (dashed) per vehicle, in X, Y, Z."""
    fig = Figure(figsize=(9, 7.8), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    for ax, a, p in zip(axs, AXES, "abc"):
        for vid in d.ids:
            dv = d.v[vid]
            for j, ls in ((1, "-"), (2, "--")):
                col = f"k{j}_{a}"
                if d.has(vid, col):
                    ax.plot(dv["t_s"], dv[col], color=d.color[vid], ls=ls, lw=1.1,
                            label=f"{vid} k{j}")
        ax.set_title(f"{p}) in {a.upper()}", loc="left", fontsize=10)
        ax.set_ylabel("gain [-]")
        _phase_lines(ax, d.info)
        _legend(ax, fontsize=7, ncol=3)
    return _finish(fig, axs, path, dpi, "Fig. 11 - adaptive gains (eq. 17)")


def plot_coverage(arrays: LogArrays, d: _Data, path: Path, dpi: int) -> Path:
    """Top view: sprayed raster, field, obstacles and tracks."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Circle

    r = coverage_raster(arrays, d.info)
    img = np.full(r.covered.shape, np.nan)
    img[r.eligible] = 0.0
    img[r.eligible & r.covered] = 1.0
    img[~r.eligible & r.covered] = 0.5
    fig = Figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot()
    cmap = ListedColormap(["#f4a3a3", "#d9e8f5", "#7cc47c"])
    ax.imshow(img, origin="lower", extent=r.extent, cmap=cmap, vmin=0, vmax=1,
              interpolation="nearest")
    poly = d.info.boundary_array
    closed = np.vstack([poly, poly[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="darkgreen", lw=1.5, label="field boundary")
    for k, hole in enumerate(d.info.hole_arrays):
        hc = np.vstack([hole, hole[:1]])
        ax.plot(hc[:, 0], hc[:, 1], color="navy", lw=1.2,
                label="hole (no-fly, no-spray)" if k == 0 else None)
    for k, ob in enumerate(d.info.obstacles):
        ax.add_patch(Circle(ob.center_enu_m, ob.radius_m, color="0.3", alpha=0.7,
                            label="obstacle" if k == 0 else None))
    for vid in d.ids:
        dv = d.v[vid]
        ax.plot(dv["pos_enu_x_m"], dv["pos_enu_y_m"], color=d.color[vid], lw=0.8,
                label=d.label(vid))
    ax.plot([], [], color="#7cc47c", lw=6, label="sprayed")
    ax.plot([], [], color="#f4a3a3", lw=6, label="missed")
    ax.set_aspect("equal")
    ax.set_xlabel("x (East) [m]")
    ax.set_ylabel("y (North) [m]")
    ax.grid(True, alpha=0.35)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(f"Coverage: {100 * r.fraction:.2f} % of the sprayable field "
                 f"(swath {d.info.swath_width_m:g} m, raster {r.resolution_m:g} m)")
    fig.savefig(path, dpi=dpi)
    return path


def write_all_plots(arrays: LogArrays, mission_info: MissionInfo, out_dir: str | Path, *,
                    dpi: int = 100, max_points: int = 2000) -> list[Path]:
    """Write every PNG of :data:`FIGURE_NAMES` into ``out_dir``; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = _Data(arrays, mission_info, max_points)
    xyz = lambda pre, suf, unit: [(f"{pre}_{a}{suf}", f"{p}) in {a.upper()}", unit)  # noqa: E731
                                  for a, p in zip(AXES, "abc")]
    deg = 180.0 / math.pi
    jobs: list[tuple[str, Callable[[Path], Path]]] = [
        (FIGURE_NAMES[0], lambda p: plot_3d_flight(d, p, dpi)),
        (FIGURE_NAMES[1], lambda p: _time_series(
            d, p, dpi, "Fig. 5 - position (ENU; dashed: reference)", xyz("pos_enu", "_m", "[m]"),
            [f"ref_enu_{a}_m" for a in AXES])),
        (FIGURE_NAMES[2], lambda p: _time_series(
            d, p, dpi, "Fig. 6 - linear velocity (ENU; dashed: reference)",
            xyz("vel_enu", "_m_s", "[m/s]"), [f"ref_vel_enu_{a}_m_s" for a in AXES])),
        (FIGURE_NAMES[3], lambda p: _formation(d, p, dpi)),
        (FIGURE_NAMES[4], lambda p: plot_distances(d, p, dpi)),
        (FIGURE_NAMES[5], lambda p: _time_series(
            d, p, dpi, "Fig. 9 - attitude (Z-Y-X Euler, FLU in ENU; dashed: command)",
            [("roll_rad", "a) roll phi", "[deg]"), ("pitch_rad", "b) pitch theta", "[deg]"),
             ("yaw_rad", "c) yaw psi", "[deg]")],
            ["roll_cmd_rad", "pitch_cmd_rad", "yaw_cmd_rad"], scale=deg)),
        (FIGURE_NAMES[6], lambda p: plot_control_inputs(d, p, dpi)),
        (FIGURE_NAMES[7], lambda p: plot_gains(d, p, dpi)),
        (FIGURE_NAMES[8], lambda p: plot_coverage(arrays, d, p, dpi)),
    ]
    return [fn(out / name) for name, fn in jobs]


def _formation(d: _Data, path: Path, dpi: int) -> Path:
    """Fig. 7: eq. (11) formation errors of the followers; leader: its tracking error.

    Both recomputed from the logged positions and references (`metrics.reference_errors`).
    """
    fig = Figure(figsize=(9, 7.8), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    for ax, a, p in zip(axs, AXES, "abc"):
        for vid in d.ids:
            dv = d.v[vid]
            if d.has(vid, f"{_FORM_ERR}{a}_m"):
                ax.plot(dv["t_s"], dv[f"{_FORM_ERR}{a}_m"], color=d.color[vid], lw=1.1,
                        label=f"{vid} e (eq. 11)")
            elif vid == d.leader and d.has(vid, f"{_TRACK_ERR}{a}_m"):
                ax.plot(dv["t_s"], dv[f"{_TRACK_ERR}{a}_m"], color=d.color[vid], lw=1.1,
                        label=f"{vid} tracking error")
        ax.axhspan(-0.05, 0.05, color="green", alpha=0.08, lw=0)
        ax.set_title(f"{p}) in {a.upper()}  (band: +-0.05 m)", loc="left", fontsize=10)
        ax.set_ylabel("[m]")
        _phase_lines(ax, d.info)
        _legend(ax, fontsize=7, ncol=3)
    return _finish(fig, axs, path, dpi, "Fig. 7 - formation errors")
