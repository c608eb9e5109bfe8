"""Per-tick flight log: one row per vehicle per control tick, columnar and preallocated.

The column registry :data:`COLUMNS` is the single source of truth for the log schema; it is
what :mod:`companion.report.metrics` and :mod:`companion.report.plots` read, what the CSV
header contains, and what ``docs/log-format.md`` documents (a test checks that every column
in the registry appears there).

Storage is one float64 matrix ``(rows, n_columns)`` that doubles when full.  The two
non-numeric columns are stored as codes: ``vehicle`` as the index into ``vehicle_ids`` and
``phase`` as the index into :data:`PHASES`; the CSV and :meth:`TickLog.to_arrays` turn them
back into strings.

Three ways to record, fastest first (the in-process sim records ~30k rows per wall-second):

``append_rows(rows)``
    bulk copy of a ``(k, n_columns)`` float block (for example a chunk a numba loop filled).
``new_tick(t_s)``
    returns a writable ``(n_vehicles, n_columns)`` view of the next tick's rows (``t_s`` and
    ``vehicle`` already set, every other cell NaN); fill it with the slices of :data:`GROUPS`
    / :data:`COL`, e.g. ``blk[:, GROUPS["pos_enu_m"]] = states[:, 0:3]``.  The view is only
    valid until the next ``new_tick``/``append_*`` call (the buffer may be reallocated).
``append_tick(t_s, phase, **groups)``
    convenience: keyword per group (``pos_enu_m=(N,3)``, ``thrust_cmd_n=(N,)``, ...).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

PHASES: tuple[str, ...] = ("takeoff", "coverage", "landing", "landed", "px4_land", "px4_hold")
"""Mission phases; the ``phase`` column stores the index into this tuple.  ``px4_land``: the
companion has handed the vehicles to PX4's Land mode (end of mission or a safety landing) and
sends no setpoints; ``px4_hold``: it holds the fleet in PX4's Hold mode (a vehicle broke a
safety rule; the others wait before they land) and sends no setpoints.  Such rows keep the
telemetry, and their command columns are what the law would have sent, not flown.  Appended
last so that the codes of the others stay the same."""

PHASE_CODE: Mapping[str, int] = {name: i for i, name in enumerate(PHASES)}


@dataclass(frozen=True, slots=True)
class ColumnSpec:
    """One log column.

    ``required`` columns must be finite in every row (the NaN check of the metrics);
    optional ones may be NaN throughout for a vehicle (e.g. the leader has no eq. (11)
    error, the PX4-style inner loop has no attitude sliding surfaces), but not only part
    of the time.
    """

    name: str
    unit: str
    frame: str
    description: str
    required: bool = False


def _xyz(prefix: str, suffix: str, unit: str, frame: str, desc: str, required: bool = False):
    return [ColumnSpec(f"{prefix}_{a}{suffix}", unit, frame, f"{desc}, {a} component", required)
            for a in "xyz"]


_C = ColumnSpec
COLUMNS: tuple[ColumnSpec, ...] = tuple(
    [
        _C("t_s", "s", "-", "mission time of the control tick (the same for every vehicle of "
           "a tick)", True),
        _C("vehicle", "-", "-", "vehicle id (CSV: id string; in memory: index into vehicle_ids)",
           True),
        _C("phase", "-", "-", "mission phase: takeoff | coverage | landing | landed | px4_land "
           "| px4_hold (in memory: index into PHASES)", True),
    ]
    + _xyz("pos_enu", "_m", "m", "ENU world", "vehicle position", True)
    + _xyz("vel_enu", "_m_s", "m/s", "ENU world", "vehicle velocity", True)
    + [
        _C("roll_rad", "rad", "FLU body in ENU, Z-Y-X", "roll angle phi", True),
        _C("pitch_rad", "rad", "FLU body in ENU, Z-Y-X", "pitch angle theta (positive nose-down)",
           True),
        _C("yaw_rad", "rad", "FLU body in ENU, Z-Y-X",
           "yaw angle psi (from East, counter-clockwise)", True),
    ]
    + _xyz("ref_enu", "_m", "m", "ENU world",
           "position reference of this vehicle (its formation slot incl. APF deflection; "
           "leader: its path reference)", True)
    + _xyz("ref_vel_enu", "_m_s", "m/s", "ENU world", "velocity reference of this vehicle")
    + _xyz("acc_cmd_enu", "_m_s2", "m/s^2", "ENU world",
           "virtual control f of eq. (18)/(19) (commanded acceleration)")
    + [
        _C("thrust_cmd_n", "N", "FLU body z", "commanded collective thrust u_z (eq. 4), after "
           "saturation", True),
        _C("thrust_cmd_norm", "-", "-", "thrust_cmd_n / (4 * max_thrust_per_motor_n), 0..1"),
        _C("thrust_clamped", "0/1", "-", "1 if the position layer clamped the thrust or tilt "
           "command this tick"),
        _C("roll_cmd_rad", "rad", "FLU body in ENU, Z-Y-X", "commanded roll phi_d (eq. 4)", True),
        _C("pitch_cmd_rad", "rad", "FLU body in ENU, Z-Y-X", "commanded pitch theta_d (eq. 4)",
           True),
        _C("yaw_cmd_rad", "rad", "FLU body in ENU, Z-Y-X", "commanded yaw psi_d", True),
    ]
    + _xyz("torque_cmd", "_n_m", "N m", "FLU body",
           "attitude-controller torque command u_phi, u_theta, u_psi (NaN if not available)")
    + [_C(f"motor_thrust_{k}_n", "N", "FLU body z", f"actual (lagged, saturated) thrust of "
          f"motor {k}") for k in (1, 2, 3, 4)]
    + _xyz("form_err", "_m", "m", "ENU world",
           "eq. (11) consensus formation error e_i of this vehicle (leader: NaN)")
    + _xyz("slot_err", "_m", "m", "ENU world",
           "pos minus this vehicle's reference ref_enu (leader: tracking error)", True)
    + [_C(f"s_{a}", "m/s (c1=1)", "ENU world", f"position sliding surface s_{a} of eq. (13)")
       for a in "xyz"]
    + [_C(f"s_{a}", "rad/s (c1=1)", "FLU body", f"attitude sliding surface s_{a} of eq. (25)")
       for a in ("roll", "pitch", "yaw")]
    + [_C(f"k{j}_{a}", "-", "-", f"adaptive gain k{j}^{a} of eq. (17)")
       for a in "xyz" for j in (1, 2)]
    + [
        _C("nearest_obstacle_m", "m", "-", "distance from the logged position to the nearest "
           "obstacle cylinder's surface (side, rim or top; negative inside), written by the "
           "recorder; informational (metrics recompute it from pos and the mission)"),
        _C("nearest_vehicle_m", "m", "-", "3-D distance from the logged position to the "
           "nearest other vehicle's, written by the recorder; informational (metrics "
           "recompute it from pos)"),
        _C("spraying", "0/1", "-", "1 while this vehicle's boom is on (coverage metric uses "
           "it): with a `spray` section the vehicle's own gate (on a lane, over the field, "
           "outside the holes, fast enough, not detouring), else the whole coverage phase", True),
    ]
    + _xyz("wind_f_enu", "_n", "N", "ENU world", "disturbance force d_ext acting on the vehicle")
    + _xyz("wind_tau", "_n_m", "N m", "FLU body", "disturbance torque acting on the vehicle")
    + [
        _C("state_lag_s", "s", "-", "how much older this row's state estimate is than the "
           "freshest one of the same tick (companion clock; 0 in companion sim, where every "
           "estimate is of the tick's instant); the separation metric and rule compare "
           "positions predicted to the same instant with it"),
    ]
)

COLUMN_NAMES: tuple[str, ...] = tuple(c.name for c in COLUMNS)
N_COLUMNS = len(COLUMNS)
COL: Mapping[str, int] = {name: i for i, name in enumerate(COLUMN_NAMES)}
"""Column name -> column index in the float buffer."""
REQUIRED_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.required)


def _group(first: str, width: int) -> slice:
    i = COL[first]
    return slice(i, i + width)


GROUPS: Mapping[str, slice] = {
    **{name: slice(i, i + 1) for name, i in COL.items()},
    "pos_enu_m": _group("pos_enu_x_m", 3),
    "vel_enu_m_s": _group("vel_enu_x_m_s", 3),
    "euler_rad": _group("roll_rad", 3),
    "ref_enu_m": _group("ref_enu_x_m", 3),
    "ref_vel_enu_m_s": _group("ref_vel_enu_x_m_s", 3),
    "acc_cmd_enu_m_s2": _group("acc_cmd_enu_x_m_s2", 3),
    "euler_cmd_rad": _group("roll_cmd_rad", 3),
    "torque_cmd_n_m": _group("torque_cmd_x_n_m", 3),
    "motor_thrust_n": _group("motor_thrust_1_n", 4),
    "form_err_m": _group("form_err_x_m", 3),
    "slot_err_m": _group("slot_err_x_m", 3),
    "s_pos": _group("s_x", 3),
    "s_att": _group("s_roll", 3),
    "gains": _group("k1_x", 6),  # k1_x, k2_x, k1_y, k2_y, k1_z, k2_z == gains(3,2).ravel()
    "wind_f_enu_n": _group("wind_f_enu_x_n", 3),
    "wind_tau_n_m": _group("wind_tau_x_n_m", 3),
}
"""Group name -> column slice; every single column is also a group of width 1."""

LogArrays = dict[str, np.ndarray]
"""``to_arrays()`` result: column name -> (rows,) array; ``vehicle``/``phase`` are str arrays."""

_I_T = COL["t_s"]
_I_VEH = COL["vehicle"]
_I_PHASE = COL["phase"]


class TickLog:
    """Growable columnar recorder, one row per vehicle per control tick.

    Parameters
    ----------
    vehicle_ids
        Vehicle ids in the order the ``vehicle`` index refers to.
    capacity_ticks
        Initial capacity in ticks (rows = ticks * n_vehicles); doubles when full.
    """

    def __init__(self, vehicle_ids: Sequence[str], capacity_ticks: int = 4096) -> None:
        ids = tuple(str(v) for v in vehicle_ids)
        if not ids or len(set(ids)) != len(ids):
            raise ValueError(f"vehicle_ids must be non-empty and unique, got {ids!r}")
        self.vehicle_ids: tuple[str, ...] = ids
        self.n_vehicles = len(ids)
        self._n = 0
        self._buf = self._alloc(max(1, int(capacity_ticks)) * self.n_vehicles)

    # -- storage ---------------------------------------------------------------------------
    def _alloc(self, rows: int) -> np.ndarray:
        buf = np.full((rows, N_COLUMNS), np.nan)
        # pre-set the tick-major vehicle pattern so new_tick() need not write it
        buf[:, _I_VEH] = np.resize(np.arange(self.n_vehicles, dtype=float), rows)
        return buf

    def _reserve(self, extra_rows: int) -> None:
        need = self._n + extra_rows
        if need <= self._buf.shape[0]:
            return
        rows = self._buf.shape[0]
        while rows < need:
            rows *= 2
        rows += (-rows) % self.n_vehicles
        new = self._alloc(rows)
        new[: self._n] = self._buf[: self._n]
        self._buf = new

    def __len__(self) -> int:
        return self._n

    @property
    def data(self) -> np.ndarray:
        """Read-only ``(rows, N_COLUMNS)`` view of the recorded rows (codes, not strings)."""
        v = self._buf[: self._n]
        v.flags.writeable = False
        return v

    # -- recording -------------------------------------------------------------------------
    def new_tick(self, t_s: float) -> np.ndarray:
        """Start a tick: return its writable ``(n_vehicles, N_COLUMNS)`` block.

        ``t_s`` and ``vehicle`` are set, everything else is NaN.  Set ``phase`` too
        (``blk[:, COL["phase"]] = PHASE_CODE["coverage"]``).  Rows must start on a tick
        boundary (do not mix with ``append_rows`` of partial ticks).
        """
        n, nv = self._n, self.n_vehicles
        if n + nv > self._buf.shape[0]:
            self._reserve(nv)
        blk = self._buf[n : n + nv]
        blk[:, _I_T] = t_s
        self._n = n + nv
        return blk

    def reserve_ticks(self, n_ticks: int) -> tuple[np.ndarray, int]:
        """Make room for ``n_ticks`` more ticks; return the buffer and the next free row.

        For a compiled writer: it fills whole ticks (``t_s``, its columns; the vehicle column
        is preset, the rest NaN) from that row on and then calls `commit_ticks`.
        """
        self._reserve(int(n_ticks) * self.n_vehicles)
        return self._buf, self._n

    def commit_ticks(self, n_ticks: int) -> None:
        """Count ``n_ticks`` ticks written after `reserve_ticks` as recorded."""
        self._n += int(n_ticks) * self.n_vehicles

    def append_tick(self, t_s: float, phase: str | int | Sequence[int], **groups) -> None:
        """Record one tick from per-group arrays, e.g. ``pos_enu_m=(N,3)``, ``thrust_cmd_n=(N,)``.

        ``phase`` is a phase name, a code, or one code per vehicle.  Unknown group names
        raise ``KeyError`` (listing the valid ones); missing groups stay NaN.
        """
        blk = self.new_tick(t_s)
        blk[:, _I_PHASE] = PHASE_CODE[phase] if isinstance(phase, str) else phase
        for name, value in groups.items():
            try:
                sl = GROUPS[name]
            except KeyError:
                self._n -= self.n_vehicles
                blk[:] = np.nan
                blk[:, _I_VEH] = np.arange(self.n_vehicles)
                raise KeyError(f"unknown log group {name!r}; valid: {sorted(GROUPS)}") from None
            width = sl.stop - sl.start
            arr = np.asarray(value, dtype=float)
            blk[:, sl] = arr.reshape(self.n_vehicles, width) if arr.ndim else arr

    def append_rows(self, rows: np.ndarray) -> None:
        """Bulk-append raw ``(k, N_COLUMNS)`` rows (vehicle and phase as codes)."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != N_COLUMNS:
            raise ValueError(f"rows must be (k, {N_COLUMNS}), got {rows.shape}")
        self._reserve(rows.shape[0])
        self._buf[self._n : self._n + rows.shape[0]] = rows
        self._n += rows.shape[0]

    # -- export ----------------------------------------------------------------------------
    def to_arrays(self) -> LogArrays:
        """Column name -> array copy; ``vehicle`` and ``phase`` as numpy str arrays."""
        d = self._buf[: self._n]
        out: LogArrays = {name: d[:, i].copy() for i, name in enumerate(COLUMN_NAMES)}
        out["vehicle"] = np.asarray(self.vehicle_ids)[d[:, _I_VEH].astype(np.intp)]
        codes = np.nan_to_num(d[:, _I_PHASE], nan=len(PHASES)).astype(np.intp)
        out["phase"] = np.asarray(PHASES + ("unset",))[codes]  # "unset": phase never written
        return out

    def to_csv(self, path: str | Path) -> Path:
        """Write the log as CSV (header = :data:`COLUMN_NAMES`, NaN written as ``nan``)."""
        path = Path(path)
        with path.open("w", newline="") as fh:
            fh.write(",".join(COLUMN_NAMES) + "\n")
            self._write_rows(fh, 0)
        return path

    def append_csv(self, path: str | Path, start_row: int) -> int:
        """Append rows ``start_row:`` to the CSV at ``path``; return the rows written so far.

        With ``start_row`` 0 the file is created, header first.  For a log that must survive
        its process (a companion that may be killed).
        """
        path = Path(path)
        with path.open("w" if start_row == 0 else "a", newline="") as fh:
            if start_row == 0:
                fh.write(",".join(COLUMN_NAMES) + "\n")
            self._write_rows(fh, start_row)
        return self._n

    def _write_rows(self, fh, begin: int) -> None:
        fmt = ",".join("%s" if name in ("vehicle", "phase") else "%.10g" for name in COLUMN_NAMES)
        ids = self.vehicle_ids
        chunk = 20000
        for start in range(begin, self._n, chunk):
            rows = self._buf[start : min(self._n, start + chunk)].tolist()
            lines = []
            for r in rows:
                r[_I_VEH] = ids[int(r[_I_VEH])]
                p = r[_I_PHASE]
                r[_I_PHASE] = PHASES[int(p)] if p == p else "unset"
                lines.append(fmt % tuple(r))
            if lines:
                fh.write("\n".join(lines) + "\n")

    @classmethod
    def from_csv(cls, path: str | Path) -> "TickLog":
        """Read a CSV written by :meth:`to_csv` (columns may be in any order; missing -> NaN)."""
        path = Path(path)
        with path.open(newline="") as fh:
            header = next(csv.reader(fh))
            text = fh.read()
        unknown = [h for h in header if h not in COL]
        if unknown or "vehicle" not in header:
            raise ValueError(f"{path}: unknown or missing log columns {unknown or ['vehicle']}")
        iv, ip = header.index("vehicle"), header.index("phase") if "phase" in header else -1
        str_cols = {iv} | ({ip} if ip >= 0 else set())
        num_idx = [i for i in range(len(header)) if i not in str_cols]
        strs = np.loadtxt(io.StringIO(text), delimiter=",", dtype=str, usecols=sorted(str_cols),
                          ndmin=2)
        nums = np.loadtxt(io.StringIO(text), delimiter=",", dtype=float, usecols=num_idx, ndmin=2)
        veh = strs[:, sorted(str_cols).index(iv)]
        ids = list(dict.fromkeys(veh.tolist()))
        log = cls(ids, capacity_ticks=max(1, math.ceil(len(veh) / len(ids))))
        rows = np.full((len(veh), N_COLUMNS), np.nan)
        for j, i in enumerate(num_idx):
            rows[:, COL[header[i]]] = nums[:, j]
        index = {v: k for k, v in enumerate(ids)}
        rows[:, _I_VEH] = [index[v] for v in veh]
        if ip >= 0:
            phases = strs[:, sorted(str_cols).index(ip)]
            rows[:, _I_PHASE] = [PHASE_CODE.get(p, math.nan) for p in phases]
        log.append_rows(rows)
        return log


def columns_markdown() -> str:
    """Markdown table of :data:`COLUMNS` (used to write ``docs/log-format.md``)."""
    lines = ["| column | unit | frame | meaning | required |", "|---|---|---|---|---|"]
    for c in COLUMNS:
        lines.append(f"| `{c.name}` | {c.unit} | {c.frame} | {c.description} | "
                     f"{'yes' if c.required else ''} |")
    return "\n".join(lines)
