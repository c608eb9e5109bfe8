"""What happens to a setpoint between the pilot and the in-process plant (`run_sim`).

* `Px4PositionSetpoints`: ``control.law: px4_position``: each vehicle's formation reference
  (position, velocity, acceleration feed-forward) goes to PX4's position controller
  (`sim_bridge.autopilot.px4_position`), which replaces the law's thrust and attitude in the
  pilot's output row, so the log shows what was flown.
* `SetpointDelay`: a transport latency of whole control ticks (`companion campaign`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from companion.mission.schema import Mission
from companion.pilot import ROW_EULER_D, ROW_REF_ACC, ROW_REF_POS, ROW_REF_VEL, ROW_THRUST
from sim_bridge.autopilot.px4_position import Px4PositionControl, Px4PositionParams


class Px4PositionSetpoints:
    """PX4's position control of every vehicle, fed like SET_POSITION_TARGET_LOCAL_NED.

    Normalised thrust maps to force linearly, ``T_norm * 4 T_max`` (as PX4 SIH and the
    plant's ``px4`` inner loop do); MPC_THR_HOVER is the mission model's hover thrust, the
    controller's belief (the velocity integral absorbs a heavier or lighter vehicle).
    """

    def __init__(self, mission: Mission, n: int) -> None:
        vm = mission.vehicle_model
        self.thrust_full_n = 4.0 * vm.max_thrust_per_motor_n
        hover = vm.mass_kg * vm.gravity_m_s2 / self.thrust_full_n
        prm = Px4PositionParams(mpc_thr_hover=hover)
        self.controllers = [Px4PositionControl(prm) for _ in range(n)]

    def apply(self, dt_s: float, rows: np.ndarray, out: np.ndarray) -> None:
        """Replace each pilot row's thrust and attitude by PX4's position control of its reference.

        ``rows``: the vehicles' state rows (pos 0:3, vel 3:6); ``out``: the pilot rows, in place
        (thrust [N], Euler angles [rad; FLU in ENU]).
        """
        for i, ctl in enumerate(self.controllers):
            o = out[i]
            thrust, euler = ctl.update(dt_s, rows[i, 0:3], rows[i, 3:6], o[ROW_REF_POS],
                                       o[ROW_REF_VEL], o[ROW_REF_ACC], float(o[ROW_EULER_D][2]))
            o[ROW_THRUST] = thrust * self.thrust_full_n
            o[ROW_EULER_D] = euler


class SetpointDelay:
    """FIFO of ``ticks`` setpoints per vehicle; before it fills, the first one is held."""

    def __init__(self, n: int, ticks: int) -> None:
        if ticks < 0:
            raise ValueError(f"setpoint delay must be >= 0 ticks, got {ticks}")
        self.ticks = ticks
        self._q: list[deque[tuple[float, np.ndarray]]] = [deque() for _ in range(n)]

    def push(self, i: int, thrust_n: float, euler_rad) -> tuple[float, np.ndarray]:
        """Queue vehicle ``i``'s setpoint; return the one ``ticks`` older (the oldest before)."""
        q = self._q[i]
        q.append((float(thrust_n), np.array(euler_rad, dtype=np.float64)))
        if len(q) > self.ticks + 1:
            q.popleft()
        return q[0]
