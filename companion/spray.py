"""Spraying: which vehicle's boom is on at each control tick, and the command that switches it.

The gate is :class:`SprayGate`, the MAVLink command :func:`spray_command`.

The same gate runs in `companion sim` and `companion fly`.  A vehicle sprays when

* the leader's nominal point is on a lane (not in a turn, a transit, take-off or landing),
* the vehicle (its estimated position, the nozzle) is over the field and outside every hole,
* it flies at least ``spray.min_ground_speed_m_s`` (a boom's flow is set for a ground speed;
  at the stops of the lane ends it would soak the ground), and
* its reference is less than ``spray.detour_off_m`` off its lane track (an obstacle detour of
  the APF: the swath would land off the lane).

Without a ``spray`` section in the mission the gate keeps the old whole-phase flag (every
vehicle "sprays" through the coverage phase) and no spray command is sent.
"""

from __future__ import annotations

import math

import numpy as np

from companion.mission.schema import Mission, SprayConfig
from companion.transport import mavlink_codec as codec
from flightcore.jit import kernel

__all__ = ["SprayGate", "spray_command", "spray_value"]


def spray_value(spray: SprayConfig, on: bool) -> float:
    """Return the commanded value: actuator value in [-1, 1] or PWM [us]."""
    if spray.command == "do_set_actuator":
        return spray.on_value if on else spray.off_value
    return spray.on_pwm_us if on else spray.off_pwm_us


def spray_command(sysid: int, compid: int, spray: SprayConfig, on: bool,
                  confirmation: int = 0) -> codec.MessageSpec:
    """COMMAND_LONG that switches the boom on / off as the mission's ``spray`` says."""
    value = spray_value(spray, on)
    if spray.command == "do_set_actuator":
        return codec.encode_set_actuator(sysid, compid, spray.actuator, value,
                                         spray.actuator_set, confirmation)
    return codec.encode_set_servo(sysid, compid, spray.servo_instance, value, confirmation)


def spray_command_id(spray: SprayConfig) -> int:
    """MAV_CMD of the spray command."""
    return int(codec.MavCmd.DO_SET_ACTUATOR if spray.command == "do_set_actuator"
               else codec.MavCmd.DO_SET_SERVO)


@kernel
def _gate_kernel(pos, vel, ref, nx, ny, offsets, ring_xy, ring_start, min_speed2, detour2,
                 out):
    """Set out[i] to whether vehicle i may spray.

    That is: inside the field and outside its holes (even-odd over every ring), at least at the
    minimum speed, and off its lane track by at most the detour limit.
    """
    for i in range(pos.shape[0]):
        x, y = pos[i, 0], pos[i, 1]
        inside = False
        for r in range(ring_start.shape[0] - 1):
            a, b = ring_start[r], ring_start[r + 1]
            for k in range(a, b):
                x0, y0 = ring_xy[k, 0], ring_xy[k, 1]
                j = k + 1 if k + 1 < b else a
                x1, y1 = ring_xy[j, 0], ring_xy[j, 1]
                if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
                    inside = not inside
        dx = ref[i, 0] - (nx + offsets[i, 0])
        dy = ref[i, 1] - (ny + offsets[i, 1])
        speed2 = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1]
        out[i] = inside and speed2 >= min_speed2 and dx * dx + dy * dy <= detour2


class SprayGate:
    """Per-tick boom state of every vehicle (mission vehicle order), see the module doc."""

    def __init__(self, mission: Mission, plan) -> None:
        self.plan = plan
        self.spray = mission.spray
        self.gated = mission.spray is not None
        f = mission.field
        rings = [np.asarray(f.boundary_enu_m, float)] + [np.asarray(h, float)
                                                        for h in f.holes_enu_m]
        self._ring_xy = np.ascontiguousarray(np.vstack(rings))
        self._ring_start = np.cumsum([0] + [len(r) for r in rings]).astype(np.int64)
        self.offsets_xy = np.array([mission.formation.offset_enu_m(v.id)[:2]
                                    for v in mission.vehicles], dtype=float)
        spray = mission.spray
        self.min_speed2 = spray.min_ground_speed_m_s ** 2 if spray is not None else 0.0
        self.detour2 = spray.detour_off_m ** 2 if spray is not None else math.inf
        self._n = len(mission.vehicles)
        self._out = np.zeros(self._n, dtype=np.bool_)
        self._all_on = np.ones(self._n, dtype=np.bool_)
        self._all_off = np.zeros(self._n, dtype=np.bool_)

    def kernel_state(self) -> tuple:
        """Return what `_gate_kernel` reads, for a compiled caller.

        (gated, ring vertices, ring starts, slot offsets, min speed^2, detour^2, output).
        """
        return (self.gated, self._ring_xy, self._ring_start, self.offsets_xy, self.min_speed2,
                self.detour2, self._out)

    def decide(self, t_s: float, pos_xy, vel_xy, ref_xy) -> np.ndarray:
        """Return (N,) bool: each vehicle's boom on at ``t_s``.

        ``pos_xy``, ``vel_xy``: estimated position / velocity, ``ref_xy``: the shaped references
        (pilot rows) [m, m/s; ENU], (N, 2) each.
        """
        if not self.gated:
            return (self._all_on if self.plan.spraying(t_s) else self._all_off).copy()
        if not self.plan.on_lane(t_s):
            return np.zeros(self._n, dtype=bool)
        nominal = self.plan.nominal(t_s)[0]
        out = self._out
        _gate_kernel(np.asarray(pos_xy, dtype=np.float64), np.asarray(vel_xy, dtype=np.float64),
                     np.asarray(ref_xy, dtype=np.float64), float(nominal[0]),
                     float(nominal[1]), self.offsets_xy, self._ring_xy, self._ring_start,
                     self.min_speed2, self.detour2, out)
        return out.copy()
