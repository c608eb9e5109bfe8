"""Synthetic flight logs with known metric answers (shared by the report tests)."""

from __future__ import annotations

import math

import numpy as np

from companion.obstacle import Obstacle
from companion.report.info import MissionInfo
from companion.report.log import TickLog

DT = 0.1
T_END = 40.0
IDS = ("uav1", "uav2", "uav3")


def _info(**kw) -> MissionInfo:
    base = dict(field_boundary_enu_m=((-2, -3), (40, -3), (40, 3), (-2, 3)),
                obstacles=(Obstacle((20.0, 3.0), 0.5),), vehicle_ids=IDS, leader_id="uav1",
                swath_width_m=1.0, max_thrust_per_motor_n=8.0,
                receive_weights={"uav2": {"uav1": 1.0}, "uav3": {"uav2": 1.0}})
    base.update(kw)
    return MissionInfo(**base)


def _synthetic(time_scale: float = 1.0) -> dict[str, np.ndarray]:
    """Leader along +x at 1 m/s, followers 1 m behind at y = +-1.5; take-off 0-5 s
    (z = 0.4 t), coverage to 30 s, landing to 35 s, landed after.

    Graph uav1 -> uav2 -> uav3 (weights 1).  The references are set so that the eq. (11)
    errors recomputed from pos - ref are the known answers (the logged form_err columns say
    the same): uav2 e_x = 0.1 (never settles), uav3 e_x = 0.2 exp(-t) (settles at the first
    tick after ln 4 s), leader slot error (0.03, 0.04, 0) (norm 0.05),
    roll 0.1 after take-off (0.5 before), uav2 motor 1 at T_max for 1 s, uav3 thrust
    alternating +-0.1 N every tick (TV 2 N/s)."""
    log = TickLog(IDS, capacity_ticks=64)
    n = int(round(T_END / DT))
    for k in range(n):
        t = round(k * DT, 10)
        tt = t * time_scale
        z = min(0.4 * tt, 2.0) if tt < 30 else max(2.0 - 0.4 * (tt - 30), 0.0)
        phase = ("takeoff" if tt < 5 else "coverage" if tt < 30 else "landing" if tt < 35
                 else "landed")
        x = np.array([tt, tt - 1, tt - 1])
        y = np.array([0.0, 1.5, -1.5])
        pos = np.column_stack([x, y, np.full(3, z)])
        form = np.zeros((3, 3))
        form[0] = np.nan
        form[1, 0] = 0.1
        form[2, 0] = 0.2 * math.exp(-t)
        slot = np.zeros((3, 3))
        slot[0] = (0.03, 0.04, 0.0)
        slot[1] = slot[0] + form[1]            # e_2 = slot_2 - slot_1
        slot[2] = slot[1] + form[2]            # e_3 = slot_3 - slot_2
        roll = 0.5 if z < 0.5 and tt < 5 else 0.1
        motors = np.full((3, 4), 4.0)
        if 20.0 <= t < 21.0 - 1e-9:
            motors[1, 0] = 8.0
        thrust = np.array([15.7, 15.7, 15.7 + (0.1 if k % 2 else -0.1)])
        log.append_tick(t, phase, pos_enu_m=pos, vel_enu_m_s=np.zeros((3, 3)),
                        euler_rad=np.column_stack([np.full(3, roll), np.zeros(3), np.zeros(3)]),
                        ref_enu_m=pos - slot, form_err_m=form, slot_err_m=slot,
                        thrust_cmd_n=thrust, euler_cmd_rad=np.zeros((3, 3)),
                        motor_thrust_n=motors, spraying=1.0 if phase == "coverage" else 0.0)
    return log.to_arrays()
