"""Writes one control tick of every vehicle into a TickLog (shared by `sim` and `fly`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from companion.pilot import PilotOutput
from companion.report.log import COL, PHASE_CODE, TickLog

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


class TickRecorder:
    """Fills a :class:`TickLog` from states, pilot outputs and (in-process) plant internals."""

    def __init__(self, vehicle_ids: Sequence[str], leader_id: str, obstacles_xyr,
                 max_collective_thrust_n: float, capacity_ticks: int = 16384) -> None:
        self.vehicle_ids = tuple(vehicle_ids)
        self.leader_id = leader_id
        self.log = TickLog(self.vehicle_ids, capacity_ticks=capacity_ticks)
        self._obs = [(float(x), float(y), float(r)) for x, y, r in obstacles_xyr]
        self._thrust_full = float(max_collective_thrust_n)

    def _nearest_obstacle(self, x: float, y: float) -> float:
        best = math.inf
        for ox, oy, r in self._obs:
            d = math.hypot(x - ox, y - oy) - r
            if d < best:
                best = d
        return best

    def record(self, t_s: float, phase: str, spraying: bool, states: np.ndarray,
               outputs: Mapping[str, PilotOutput], plant: np.ndarray | None = None) -> None:
        """``states``: (N, 9) pos, vel, euler [ENU/FLU]; ``plant``: (N, 16) plant internals
        (torque demand, motor thrusts, attitude sliding surfaces, wind) or None (MAVLink runs)."""
        blk = self.log.new_tick(t_s)
        blk[:, _PHASE] = PHASE_CODE[phase]
        blk[:, _STATE_COLS] = states
        if plant is not None:
            blk[:, _PLANT_COLS] = plant
        pos = states[:, 0:3]
        n = len(self.vehicle_ids)
        for i, vid in enumerate(self.vehicle_ids):
            out = outputs[vid]
            c = out.command
            ref = out.reference
            nearest_v = math.inf
            for j in range(n):
                if j != i:
                    d = math.dist(pos[i], pos[j])
                    if d < nearest_v:
                        nearest_v = d
            (k1x, k2x), (k1y, k2y), (k1z, k2z) = c.adaptive_gains
            fe = _NAN3 if vid == self.leader_id else c.formation_error_enu_m
            blk[i, _PILOT_COLS] = (
                *ref.pos_enu_m, *ref.vel_enu_m_s, *c.acc_cmd_enu_m_s2,
                c.thrust_n, c.thrust_n / self._thrust_full, float(c.saturated), *c.euler_d_rad,
                *fe, *c.tracking_error_enu_m, *c.sliding_s, k1x, k2x, k1y, k2y, k1z, k2z,
                self._nearest_obstacle(pos[i, 0], pos[i, 1]), nearest_v, float(spraying))
