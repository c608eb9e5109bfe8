"""Writes one control tick of every vehicle into a TickLog (shared by `sim` and `fly`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from companion import pilot as _pl
from companion.obstacle import nearest_distance
from companion.pilot import PilotOutput
from companion.report.log import COL, PHASE_CODE, TickLog
from flightcore.jit import kernel

# Column indices written from the pilot's output, in the order of _pilot_values().
_PILOT_COLS = np.array([COL[c] for c in (
    "ref_enu_x_m", "ref_enu_y_m", "ref_enu_z_m",
    "ref_vel_enu_x_m_s", "ref_vel_enu_y_m_s", "ref_vel_enu_z_m_s",
    "acc_cmd_enu_x_m_s2", "acc_cmd_enu_y_m_s2", "acc_cmd_enu_z_m_s2",
    "thrust_cmd_n", "thrust_cmd_norm", "thrust_clamped",
    "roll_cmd_rad", "pitch_cmd_rad", "yaw_cmd_rad",
    "form_err_x_m", "form_err_y_m", "form_err_z_m",
    "slot_err_x_m", "slot_err_y_m", "slot_err_z_m",
    "s_x", "s_y", "s_z", "k1_x", "k2_x", "k1_y", "k2_y", "k1_z", "k2_z",
    "nearest_obstacle_m", "nearest_vehicle_m", "spraying")])
_STATE_COLS = np.array([COL[c] for c in (
    "pos_enu_x_m", "pos_enu_y_m", "pos_enu_z_m", "vel_enu_x_m_s", "vel_enu_y_m_s",
    "vel_enu_z_m_s", "roll_rad", "pitch_rad", "yaw_rad")])
_PLANT_COLS = np.array([COL[c] for c in (
    "torque_cmd_x_n_m", "torque_cmd_y_n_m", "torque_cmd_z_n_m",
    "motor_thrust_1_n", "motor_thrust_2_n", "motor_thrust_3_n", "motor_thrust_4_n",
    "s_roll", "s_pitch", "s_yaw",
    "wind_f_enu_x_n", "wind_f_enu_y_n", "wind_f_enu_z_n",
    "wind_tau_x_n_m", "wind_tau_y_n_m", "wind_tau_z_n_m")])
_PHASE = COL["phase"]
_NAN3 = (math.nan, math.nan, math.nan)

# Pilot-row columns (`FormationPilot.step_rows` layout) copied one-to-one into the log.
_ROW_SRC, _ROW_DST = (np.array(v, dtype=np.int64) for v in zip(*(
    [(_pl.ROW_REF_POS.start + k, COL[f"ref_enu_{a}_m"]) for k, a in enumerate("xyz")]
    + [(_pl.ROW_REF_VEL.start + k, COL[f"ref_vel_enu_{a}_m_s"]) for k, a in enumerate("xyz")]
    + [(_pl.ROW_ACC_CMD.start + k, COL[f"acc_cmd_enu_{a}_m_s2"]) for k, a in enumerate("xyz")]
    + [(_pl.ROW_THRUST, COL["thrust_cmd_n"]), (_pl.ROW_SATURATED, COL["thrust_clamped"])]
    + [(_pl.ROW_EULER_D.start + k, COL[c])
       for k, c in enumerate(("roll_cmd_rad", "pitch_cmd_rad", "yaw_cmd_rad"))]
    + [(_pl.ROW_TRACK_ERR.start + k, COL[f"slot_err_{a}_m"]) for k, a in enumerate("xyz")]
    + [(_pl.ROW_S.start + k, COL[f"s_{a}"]) for k, a in enumerate("xyz")]
    + [(_pl.ROW_GAINS.start + 2 * k + j, COL[f"k{j + 1}_{a}"])
       for k, a in enumerate("xyz") for j in (0, 1)])))
_FORM_SRC = np.array([_pl.ROW_FORM_ERR.start + k for k in range(3)], dtype=np.int64)
_FORM_DST = np.array([COL[f"form_err_{a}_m"] for a in "xyz"], dtype=np.int64)
_I_THRUST_NORM = COL["thrust_cmd_norm"]
_I_NEAREST_OBS = COL["nearest_obstacle_m"]
_I_NEAREST_VEH = COL["nearest_vehicle_m"]
_I_SPRAY = COL["spraying"]
_I_LAG = COL["state_lag_s"]


@kernel
def _record_kernel(blk, phase_code, spraying, states, state_cols, prow, row_src, row_dst,
                   form_src, form_dst, leader, thrust_full, obs, plant, plant_cols, has_plant,
                   state_lag):
    """Fill one tick's log block (N, n_columns) from (N, 9) states and pilot rows.

    ``spraying``: (N,) boom state per vehicle (1.0 on); ``state_lag``: (N,) [s].
    """
    n = blk.shape[0]
    for i in range(n):
        blk[i, _PHASE] = phase_code
        for c in range(state_cols.shape[0]):
            blk[i, state_cols[c]] = states[i, c]
        if has_plant:
            for c in range(plant_cols.shape[0]):
                blk[i, plant_cols[c]] = plant[i, c]
        for c in range(row_src.shape[0]):
            blk[i, row_dst[c]] = prow[i, row_src[c]]
        for c in range(3):
            blk[i, form_dst[c]] = np.nan if i == leader else prow[i, form_src[c]]
        blk[i, _I_THRUST_NORM] = prow[i, _pl.ROW_THRUST] / thrust_full
        x = states[i, 0]
        y = states[i, 1]
        z = states[i, 2]
        # NaN (not measured) rather than inf when there is nothing to be near; the distance
        # to the solid cylinder's surface (side, rim or top; companion.obstacle, the one the
        # APF, the safety check and the metrics use): a vehicle above a low obstacle is that
        # far from it, not inside it
        blk[i, _I_NEAREST_OBS] = nearest_distance(x, y, z, obs) if obs.shape[0] > 0 else np.nan
        best = np.inf if n > 1 else np.nan
        for j in range(n):
            if j != i:
                dx = x - states[j, 0]
                dy = y - states[j, 1]
                dz = z - states[j, 2]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                if d < best:
                    best = d
        blk[i, _I_NEAREST_VEH] = best
        blk[i, _I_SPRAY] = spraying[i]
        blk[i, _I_LAG] = state_lag[i]


class TickRecorder:
    """Fills a :class:`TickLog` from states, pilot outputs and (in-process) plant internals."""

    def __init__(self, vehicle_ids: Sequence[str], leader_id: str, obstacles_xyrh,
                 max_collective_thrust_n: float, capacity_ticks: int = 16384) -> None:
        """Set up the recorder of the vehicles ``vehicle_ids`` (the leader is ``leader_id``).

        ``obstacles_xyrh``: ``(x, y, radius, height)`` per obstacle cylinder [m; ENU] (the log's
        ``nearest_obstacle_m`` is the distance to its surface).
        """
        self.vehicle_ids = tuple(vehicle_ids)
        self.leader_id = leader_id
        self.log = TickLog(self.vehicle_ids, capacity_ticks=capacity_ticks)
        self._obs = [(float(x), float(y), float(r), float(h)) for x, y, r, h in obstacles_xyrh]
        self._obs_arr = np.array(self._obs, dtype=np.float64).reshape(-1, 4)
        self._thrust_full = float(max_collective_thrust_n)
        self._leader_index = self.vehicle_ids.index(leader_id)
        self._no_plant = np.zeros((len(self.vehicle_ids), len(_PLANT_COLS)))
        self._prow = np.full((len(self.vehicle_ids), _pl.ROW_COLS), np.nan)
        self._spray = np.zeros(len(self.vehicle_ids))
        self._no_lag = np.zeros(len(self.vehicle_ids))

    def kernel_state(self) -> tuple:
        """Return the constant arguments of `_record_kernel`, for a compiled caller.

        (state columns, pilot-row sources and targets, formation-error sources and targets,
        leader index, full collective thrust, obstacles, plant columns, zero lags, the time
        column).
        """
        return (_STATE_COLS, _ROW_SRC, _ROW_DST, _FORM_SRC, _FORM_DST, self._leader_index,
                self._thrust_full, self._obs_arr, _PLANT_COLS, self._no_lag, COL["t_s"])

    @property
    def spray_scratch(self) -> np.ndarray:
        """(N,) boom states of the tick being recorded (1.0 on), written before each row."""
        return self._spray

    def record(self, t_s: float, phase: str, spraying, states: np.ndarray,
               outputs: Mapping[str, PilotOutput], plant: np.ndarray | None = None) -> None:
        """Record one tick at ``t_s`` [s] of every vehicle.

        ``states``: (N, 9) pos, vel, euler [ENU/FLU]; ``spraying``: one flag for the fleet or
        (N,) flags, one per vehicle; ``plant``: (N, 16) plant internals (torque demand, motor
        thrusts, attitude sliding surfaces, wind) or None (MAVLink runs).
        """
        prow = self._prow
        for i, vid in enumerate(self.vehicle_ids):
            out = outputs[vid]
            c = out.command
            ref = out.reference
            r = prow[i]
            r[_pl.ROW_REF_POS] = ref.pos_enu_m
            r[_pl.ROW_REF_VEL] = ref.vel_enu_m_s
            r[_pl.ROW_ACC_CMD] = c.acc_cmd_enu_m_s2
            r[_pl.ROW_THRUST] = c.thrust_n
            r[_pl.ROW_SATURATED] = float(c.saturated)
            r[_pl.ROW_EULER_D] = c.euler_d_rad
            r[_pl.ROW_FORM_ERR] = c.formation_error_enu_m
            r[_pl.ROW_TRACK_ERR] = c.tracking_error_enu_m
            r[_pl.ROW_S] = c.sliding_s
            r[_pl.ROW_GAINS] = np.ravel(c.adaptive_gains)
        self.record_rows(t_s, phase, spraying, states, prow, plant)

    def record_rows(self, t_s: float, phase: str, spraying, states: np.ndarray,
                    pilot_rows: np.ndarray, plant: np.ndarray | None = None,
                    state_lag_s: np.ndarray | None = None) -> None:
        """:meth:`record` for `FormationPilot.step_rows` output (one compiled call).

        ``state_lag_s``: (N,) how much older each vehicle's state is than the tick's freshest
        [s] (None: all of the same instant, as in `companion sim`).
        """
        blk = self.log.new_tick(t_s)
        spray = self._spray
        spray[:] = spraying
        _record_kernel(blk, float(PHASE_CODE[phase]), spray,
                       states, _STATE_COLS, pilot_rows,
                       _ROW_SRC, _ROW_DST, _FORM_SRC, _FORM_DST, self._leader_index,
                       self._thrust_full, self._obs_arr,
                       self._no_plant if plant is None else plant, _PLANT_COLS,
                       plant is not None, self._no_lag if state_lag_s is None else state_lag_s)
