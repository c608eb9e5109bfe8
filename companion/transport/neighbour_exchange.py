"""The neighbour-state exchange between companions as standard MAVLink messages.

One companion per drone broadcasts, every exchange period, its ``NeighbourMessage``
(:mod:`companion.formation.agent`) as three standard messages from its own ids (the vehicle's
system id, component 191 MAV_COMP_ID_ONBOARD_COMPUTER), all with the same stamp:

* ``LOCAL_POSITION_NED``: its own estimate (position, velocity);
* ``POSITION_TARGET_LOCAL_NED`` with ``coordinate_frame = MAV_FRAME_LOCAL_NED`` and only the
  acceleration fields valid (type_mask): the acceleration it commands (``xi_j''`` of eq. 15);
* ``POSITION_TARGET_LOCAL_NED`` with ``coordinate_frame = MAV_FRAME_LOCAL_OFFSET_NED``:
  its formation offset ``o_j = delta_j + Delta_j`` and its two derivatives (pos, vel, acc all
  valid): an offset relative to the leader's nominal path, which is what that frame means.

The leader's companion also sends its plan progress, ``NAMED_VALUE_FLOAT`` ``"T_MISSION"``
(mission time [s] at the stamp) and ``NAMED_VALUE_INT`` ``"PHASE"`` (:data:`PHASE_CODES`);
any companion may send "land all" as ``COMMAND_LONG`` ``MAV_CMD_NAV_LAND`` to
``target_system = 0`` (broadcast) from its component 191.

Frame: every position is in the mission frame (the mission's ENU origin), sent as local NED
(x North, y East, z Down) -- the conversion is flightcore.frames'.  Stamp: ``time_boot_ms``
of every exchange message is *fleet time* [ms], one clock all companions share (in SITL the
plant's vehicle time; on hardware the companions' system clocks disciplined by GPS/chrony),
not the sender's boot time; a receiver judges a message's age against its own fleet time.
MAVLink floats are float32: the receiver gets the values to float32 precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from companion.formation.agent import NeighbourMessage
from companion.transport.mavlink_codec import MavCmd, MessageSpec
from flightcore import frames

COMPANION_COMPONENT_ID = 191            # MAV_COMP_ID_ONBOARD_COMPUTER
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7
# POSITION_TARGET_TYPEMASK bits that *ignore* a field: x y z 1-4, vx vy vz 8-32,
# afx afy afz 64-256, force 512, yaw 1024, yaw rate 2048
_IGNORE_POS = 1 | 2 | 4
_IGNORE_VEL = 8 | 16 | 32
_IGNORE_YAW = 1024 | 2048
ACC_ONLY_MASK = _IGNORE_POS | _IGNORE_VEL | _IGNORE_YAW
OFFSET_MASK = _IGNORE_YAW

PHASE_CODES = {"waiting": 0, "takeoff": 1, "coverage": 2, "landing": 3, "landed": 4,
               "hold": 5}
PHASE_NAMES = {v: k for k, v in PHASE_CODES.items()}
T_MISSION_NAME = "T_MISSION"
PHASE_NAME = "PHASE"


class ExchangeDecodeError(ValueError):
    """An exchange message that cannot be used; the text names the message and field."""


def fleet_ms(t_s: float) -> int:
    """Fleet time [s] -> the ``time_boot_ms`` stamp (uint32, nearest ms)."""
    if not (math.isfinite(t_s) and 0.0 <= t_s < 4294967.295):
        raise ValueError(f"fleet time {t_s!r} s outside the uint32 ms range")
    return int(round(t_s * 1000.0))


def _ned(v) -> list[float]:
    return [float(c) for c in frames.enu_to_ned(v)]


def encode_neighbour_message(stamp_s: float, msg: NeighbourMessage) -> list[MessageSpec]:
    """Encode the three exchange messages of ``msg`` stamped at fleet time ``stamp_s`` [s]."""
    ms = fleet_ms(stamp_s)
    p, v, a = _ned(msg.pos_enu_m), _ned(msg.vel_enu_m_s), _ned(msg.acc_enu_m_s2)
    o, ov, oa = _ned(msg.offset_enu_m), _ned(msg.offset_vel), _ned(msg.offset_acc)
    est = ("local_position_ned", dict(time_boot_ms=ms, x=p[0], y=p[1], z=p[2],
                                      vx=v[0], vy=v[1], vz=v[2]))
    acc = ("position_target_local_ned", dict(
        time_boot_ms=ms, coordinate_frame=MAV_FRAME_LOCAL_NED, type_mask=ACC_ONLY_MASK,
        x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, afx=a[0], afy=a[1], afz=a[2],
        yaw=0.0, yaw_rate=0.0))
    off = ("position_target_local_ned", dict(
        time_boot_ms=ms, coordinate_frame=MAV_FRAME_LOCAL_OFFSET_NED, type_mask=OFFSET_MASK,
        x=o[0], y=o[1], z=o[2], vx=ov[0], vy=ov[1], vz=ov[2], afx=oa[0], afy=oa[1],
        afz=oa[2], yaw=0.0, yaw_rate=0.0))
    return [est, acc, off]


def encode_plan_progress(stamp_s: float, mission_t_s: float, phase: str) -> list[MessageSpec]:
    """Encode the leader's plan progress: mission time and phase at fleet time ``stamp_s``."""
    if phase not in PHASE_CODES:
        raise ValueError(f"unknown phase {phase!r} (one of {sorted(PHASE_CODES)})")
    ms = fleet_ms(stamp_s)
    return [("named_value_float", dict(time_boot_ms=ms, name=T_MISSION_NAME.encode(),
                                       value=float(mission_t_s))),
            ("named_value_int", dict(time_boot_ms=ms, name=PHASE_NAME.encode(),
                                     value=PHASE_CODES[phase]))]


def encode_land_all() -> MessageSpec:
    """Encode "land all": MAV_CMD_NAV_LAND to every system (target 0).

    Companions obey it and land their own vehicle (an autopilot receiving it directly lands
    too, as intended).
    """
    return ("command_long", dict(target_system=0, target_component=0,
                                 command=int(MavCmd.NAV_LAND), confirmation=0,
                                 param1=math.nan, param2=math.nan, param3=math.nan,
                                 param4=math.nan, param5=math.nan, param6=math.nan,
                                 param7=math.nan))


@dataclass(frozen=True, slots=True)
class PlanProgress:
    """The leader's plan progress as received: fleet stamp [s], mission time [s], phase."""

    stamp_s: float
    mission_t_s: float
    phase: str


@dataclass(frozen=True, slots=True)
class ReceivedNeighbour:
    """A complete neighbour message: fleet stamp [s] and the message.

    The message's ``t_s`` is that stamp converted to the receiver's mission time by the
    caller's ``mission_offset_s``.
    """

    stamp_s: float
    message: NeighbourMessage


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")


def _finite(vals, what: str) -> tuple[float, float, float]:
    out = tuple(float(x) for x in vals)
    if not all(math.isfinite(x) for x in out):
        raise ExchangeDecodeError(f"{what}: non-finite value {out}")
    return out      # type: ignore[return-value]


class ExchangeReceiver:
    """Assembles the exchange messages of other companions into neighbour messages.

    ``vehicle_of_sysid`` maps a system id to a mission vehicle id.  Messages from other
    components, unknown systems or of other kinds are ignored (the link carries the
    autopilots' telemetry too).  A neighbour message is complete when its three parts with
    one stamp arrived; a newer stamp of any part starts a new set, an older one is dropped
    (reordered), so ``latest`` never goes back in time.
    """

    def __init__(self, vehicle_of_sysid: dict[int, str]) -> None:
        self.vehicle_of_sysid = dict(vehicle_of_sysid)
        self.latest: dict[str, ReceivedNeighbour] = {}
        self.progress: PlanProgress | None = None
        self.land_all_from: str | None = None
        self._parts: dict[str, tuple[int, dict[str, Any]]] = {}
        self._t_mission: tuple[int, float] | None = None
        self._phase: tuple[int, str] | None = None
        self.dropped: int = 0

    def feed(self, msg: Any) -> str | None:
        """Take one pymavlink message; returns the vehicle id whose message just completed."""
        if msg.get_srcComponent() != COMPANION_COMPONENT_ID:
            return None
        vid = self.vehicle_of_sysid.get(msg.get_srcSystem())
        if vid is None:
            return None
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.command == int(MavCmd.NAV_LAND) and msg.target_system == 0:
                self.land_all_from = vid
            return None
        if kind == "NAMED_VALUE_FLOAT" and _name(msg.name) == T_MISSION_NAME:
            if not math.isfinite(msg.value):
                raise ExchangeDecodeError(f"NAMED_VALUE_FLOAT T_MISSION from {vid}: value "
                                          f"{msg.value} is not a finite mission time")
            self._t_mission = (msg.time_boot_ms, float(msg.value))
            self._progress()
            return None
        if kind == "NAMED_VALUE_INT" and _name(msg.name) == PHASE_NAME:
            if msg.value not in PHASE_NAMES:
                raise ExchangeDecodeError(f"NAMED_VALUE_INT PHASE from {vid}: value "
                                          f"{msg.value} is no phase code {PHASE_NAMES}")
            self._phase = (msg.time_boot_ms, PHASE_NAMES[msg.value])
            self._progress()
            return None
        if kind == "LOCAL_POSITION_NED":
            part = "est"
        elif kind == "POSITION_TARGET_LOCAL_NED":
            if msg.coordinate_frame == MAV_FRAME_LOCAL_NED and msg.type_mask == ACC_ONLY_MASK:
                part = "acc"
            elif (msg.coordinate_frame == MAV_FRAME_LOCAL_OFFSET_NED
                  and msg.type_mask == OFFSET_MASK):
                part = "off"
            else:
                raise ExchangeDecodeError(
                    f"POSITION_TARGET_LOCAL_NED from {vid}: coordinate_frame "
                    f"{msg.coordinate_frame} / type_mask {msg.type_mask} is neither the "
                    f"commanded acceleration ({MAV_FRAME_LOCAL_NED}/{ACC_ONLY_MASK}) nor the "
                    f"offset ({MAV_FRAME_LOCAL_OFFSET_NED}/{OFFSET_MASK})")
        else:
            return None
        return self._part(vid, part, msg)

    def _part(self, vid: str, part: str, msg: Any) -> str | None:
        stamp = int(msg.time_boot_ms)
        have = self.latest.get(vid)
        if have is not None and stamp <= fleet_ms(have.stamp_s):
            self.dropped += 1
            return None
        cur = self._parts.get(vid)
        if cur is None or stamp > cur[0]:
            cur = (stamp, {})
            self._parts[vid] = cur
        elif stamp < cur[0]:
            self.dropped += 1
            return None
        cur[1][part] = msg
        if len(cur[1]) < 3:
            return None
        del self._parts[vid]
        e, a, o = cur[1]["est"], cur[1]["acc"], cur[1]["off"]

        def enu(m, names, what):
            return tuple(float(c) for c in frames.ned_to_enu(
                _finite([getattr(m, n) for n in names], f"{what} from {vid}")))

        t = stamp / 1000.0
        nm = NeighbourMessage(
            vid, t,
            enu(e, ("x", "y", "z"), "LOCAL_POSITION_NED x/y/z"),
            enu(e, ("vx", "vy", "vz"), "LOCAL_POSITION_NED vx/vy/vz"),
            enu(a, ("afx", "afy", "afz"), "POSITION_TARGET_LOCAL_NED(LOCAL_NED) afx/afy/afz"),
            enu(o, ("x", "y", "z"), "POSITION_TARGET_LOCAL_NED(OFFSET) x/y/z"),
            enu(o, ("vx", "vy", "vz"), "POSITION_TARGET_LOCAL_NED(OFFSET) vx/vy/vz"),
            enu(o, ("afx", "afy", "afz"), "POSITION_TARGET_LOCAL_NED(OFFSET) afx/afy/afz"))
        self.latest[vid] = ReceivedNeighbour(t, nm)
        return vid

    def _progress(self) -> None:
        if self._t_mission is None or self._phase is None:
            return
        if self._t_mission[0] != self._phase[0]:
            return
        if self.progress is not None and self._t_mission[0] / 1000.0 <= self.progress.stamp_s:
            return
        self.progress = PlanProgress(self._t_mission[0] / 1000.0, self._t_mission[1],
                                     self._phase[1])
