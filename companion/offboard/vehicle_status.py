"""What a vehicle last reported: :class:`VehicleStatus`, updated from its telemetry."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion import frames
from companion.transport.mavlink_codec import MavLandedState, MavModeFlag, Px4Mode, StatusText

MAV_SYS_STATUS_PREARM_CHECK = 0x10000000


@dataclass(slots=True)
class VehicleStatus:
    """What the vehicle last reported (updated by :meth:`VehicleLifecycle.on_message`)."""

    autopilot: int | None = None
    mav_type: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    heartbeat_count: int = 0
    last_heartbeat_s: float = -math.inf
    heartbeat_signed: bool = False      # the last HEARTBEAT was correctly signed with our key
    last_message_s: float = -math.inf
    landed_state: int = int(MavLandedState.UNDEFINED)
    sensors_health: int | None = None
    local_ned_m: tuple[float, float, float] | None = None
    local_vel_ned_m_s: tuple[float, float, float] | None = None
    last_local_s: float = -math.inf
    global_seen: bool = False
    last_global_s: float = -math.inf
    home_seen: bool = False
    q_frd2ned: tuple[float, float, float, float] | None = None   # last ATTITUDE_QUATERNION q
    statustexts: list[StatusText] = field(default_factory=list)
    _yaw_cache: tuple[Any, float] = (None, 0.0)

    @property
    def yaw_enu_rad(self) -> float:
        """Yaw [rad; ENU, from East CCW] of the last ATTITUDE_QUATERNION (0 before one).

        Computed when asked (the safe setpoints), not per message.
        """
        q = self.q_frd2ned
        if q is None:
            return 0.0
        if self._yaw_cache[0] is not q:
            yaw = frames.quat_to_euler_zyx(frames.q_frd2ned_to_q_flu2enu(np.array(q)))[2]
            self._yaw_cache = (q, float(yaw))
        return self._yaw_cache[1]

    @property
    def armed(self) -> bool:
        """Whether the last HEARTBEAT had the armed flag."""
        return bool(self.base_mode & MavModeFlag.SAFETY_ARMED)

    @property
    def mode(self) -> Px4Mode:
        """PX4 mode of the last HEARTBEAT's custom_mode."""
        return Px4Mode.from_custom_mode(self.custom_mode)

    def apply_telemetry(self, mtype: str, msg: Any, now: float) -> bool:
        """Take one telemetry stream message (not HEARTBEAT, ACK, STATUSTEXT, PARAM_VALUE).

        Return False if ``mtype`` is none of them.  The 50 Hz streams come first: this runs for
        every message of the vehicle.
        """
        if mtype == "ATTITUDE_QUATERNION":
            q1, q2, q3, q4 = msg.q1, msg.q2, msg.q3, msg.q4
            n2 = q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4
            if math.isfinite(n2) and n2 > 0.25:                  # finite, norm > 0.5
                self.q_frd2ned = (q1, q2, q3, q4)
        elif mtype == "LOCAL_POSITION_NED":
            x, y, z = msg.x, msg.y, msg.z
            if math.isfinite(x + y + z):
                self.local_ned_m = (x, y, z)
                self.last_local_s = now
                vx, vy, vz = msg.vx, msg.vy, msg.vz
                self.local_vel_ned_m_s = (vx, vy, vz) if math.isfinite(vx + vy + vz) else None
        elif mtype == "GLOBAL_POSITION_INT":
            if msg.lat != 0 or msg.lon != 0:
                self.global_seen = True
                self.last_global_s = now
        elif mtype == "HOME_POSITION":
            self.home_seen = True
        elif mtype == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif mtype == "SYS_STATUS":
            self.sensors_health = msg.onboard_control_sensors_health
        else:
            return False
        return True


def enum_name(enum_cls: type[enum.IntEnum], value: int | None) -> str:
    """``NAME (value)`` of a MAVLink enum value, the bare value if unknown, "none" if None."""
    if value is None:
        return "none"
    try:
        return f"{enum_cls(value).name} ({int(value)})"
    except ValueError:
        return str(value)
