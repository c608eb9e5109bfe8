"""One emulated PX4 vehicle: joins commander, parameters, commands, setpoints and telemetry.

Transport-free: incoming pymavlink messages go to ``handle(msg, link)``; outgoing messages are
appended to ``link.outbox`` (the endpoint encodes and sends them).  A ``VehicleLink`` is one
MAVLink instance of the vehicle (offboard link, GCS link), with its own stream rates.
"""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.autopilot import commands
from sim_bridge.autopilot.commander import Commander
from sim_bridge.autopilot.modes import NavState
from sim_bridge.autopilot.params import (
    HASH_CHECK_NAME,
    ParamStore,
    ParamType,
    decode_bytewise,
    hash_check_fields,
    param_value_fields,
)
from sim_bridge.autopilot.payload import PayloadOutputs
from sim_bridge.autopilot.position_target import PositionTargetDropped, decode_position_target
from sim_bridge.autopilot.setpoints import SetpointRejected, decode_set_attitude_target, target_ok
from sim_bridge.autopilot.signing_gate import SigningGate
from sim_bridge.autopilot.telemetry import (
    GeodeticOrigin,
    MessageFactory,
    Snapshot,
    StreamSchedule,
    statustext_chunks,
)
from sim_bridge.autopilot.types import Severity, VehicleKinematics

COMPID_AUTOPILOT = 1
_PARAMS_PER_S = 1000.0       # PARAM_REQUEST_LIST pacing (PX4 SITL: 889 values in 0.87 s)


class VehicleLink:
    """One MAVLink instance of a vehicle: stream schedule, outbox, param-list cursor."""

    def __init__(self, name: str, rates_hz: dict[int, float]) -> None:
        self.name = name
        self.schedule = StreamSchedule(rates_hz)
        self.outbox: list = []
        self.param_queue: deque = deque()
        self._param_credit = 0.0


class EmulatedVehicle:
    """PX4 as seen on the wire for one vehicle (sysid ``sysid``, compid 1)."""

    def __init__(self, index: int, sysid: int, mass_kg: float, gravity_m_s2: float,
                 start_pos_enu_m, local_origin_enu_m, start_yaw_rad: float, origin: GeodeticOrigin,
                 boot_ready_s: float, links: list[VehicleLink],
                 param_overrides: dict | None = None, uid: int = 0,
                 signing_key=None, signing_accept_setup: bool = False) -> None:
        self.index = index
        self.sysid = sysid
        self.compid = COMPID_AUTOPILOT
        self.mass_kg = mass_kg
        self.g = gravity_m_s2
        start_enu = np.asarray(start_pos_enu_m, dtype=float).copy()
        self.start_enu = np.asarray(local_origin_enu_m, dtype=float).copy()   # PX4 local origin
        self.origin = origin
        self.uid = uid
        self.links = links
        overrides = {"MAV_SYS_ID": sysid}
        overrides.update(param_overrides or {})
        self.params = ParamStore(overrides)
        self.stats: Counter = Counter()
        self._text_id = 0
        self.signing = SigningGate(sysid, self.stats, self.text, key=signing_key,
                                   accept_setup=signing_accept_setup)
        self.t_s = 0.0
        # simulated time [s] of the last (fault-injected) reboot: time_boot_ms restarts there
        self.boot_offset_s = 0.0
        self.kin = VehicleKinematics(0.0, start_enu.copy(), np.zeros(3),
                                     np.array([0.0, 0.0, start_yaw_rad]), np.zeros(3))
        self._acc_fn = lambda: np.array([0.0, 0.0, gravity_m_s2])
        self._snapshot: Snapshot | None = None
        self.commander = Commander(self.params, mass_kg, gravity_m_s2, start_enu,
                                   start_yaw_rad, origin.alt_amsl_m, boot_ready_s, self.text)
        self.factory = MessageFactory(self)
        self.payload = PayloadOutputs()

    @property
    def thrust_full_n(self) -> float | None:
        """Collective thrust [N] at normalised thrust 1, or None for PX4's hover model.

        Set when the plant's thrust is linear in the motor command (the ``px4`` inner loop).
        """
        return self.commander.thrust_full_n

    @thrust_full_n.setter
    def thrust_full_n(self, value: float | None) -> None:
        self.commander.thrust_full_n = value

    # --- state in ---------------------------------------------------------------------------

    def set_state(self, t_s: float, row: np.ndarray, acc_fn) -> None:
        """Plant row (packed 16-wide, see ``sim_bridge.dynamics.state``) at ``t_s``."""
        self.t_s = t_s
        k = self.kin
        k.t_s = t_s
        k.pos_enu_m = row[0:3]
        k.vel_enu_m_s = row[3:6]
        k.euler_rad = row[6:9]
        k.euler_rate_rad_s = row[9:12]
        self._acc_fn = acc_fn
        self._snapshot = None

    def snapshot(self) -> Snapshot:
        """Return this tick's telemetry snapshot (built once per plant update, then shared)."""
        if self._snapshot is None:
            k = self.kin
            self._snapshot = Snapshot(self.t_s, k.pos_enu_m, k.vel_enu_m_s, k.euler_rad,
                                      k.euler_rate_rad_s, self._acc_fn, self.start_enu, self.origin,
                                      self.boot_offset_s)
        return self._snapshot

    # --- outgoing ---------------------------------------------------------------------------

    def text(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link (chunked like PX4)."""
        msgs = statustext_chunks(int(severity), text, self._text_id)
        self._text_id = (self._text_id + 1) & 0xFFFF
        for link in self.links:
            link.outbox.extend(msgs)

    def emit_telemetry(self, t_s: float, dt_s: float) -> None:
        """Append every stream message due at ``t_s`` (and paced PARAM_VALUEs) to the outboxes."""
        snap = None
        for link in self.links:
            due = link.schedule.due(t_s)
            if due:
                snap = snap or self.snapshot()
                for mid in due:
                    msg = self.factory.build(mid, snap)
                    if msg is not None:
                        link.outbox.append(msg)
            if link.param_queue:
                link._param_credit += _PARAMS_PER_S * dt_s
                while link.param_queue and link._param_credit >= 1.0:
                    link._param_credit -= 1.0
                    link.outbox.append(link.param_queue.popleft())
                if not link.param_queue:
                    link._param_credit = 0.0

    # --- incoming ---------------------------------------------------------------------------

    def handle(self, msg, link: VehicleLink) -> None:
        """Dispatch one decoded message that arrived on ``link``."""
        if not self.signing.admit(msg):
            return
        t_s = self.t_s
        mid = msg.get_msgId()
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            self.stats["rx_own_id_ignored"] += 1
            return
        if mid == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            self._on_set_attitude_target(msg, t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            self._on_set_position_target(msg, t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcSystem() == self.sysid:
                self.commander.on_gcs_heartbeat(t_s)
        elif mid in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT):
            self._on_command(msg, link, t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_SET_MODE:
            if msg.target_system not in (0, self.sysid):
                self.stats["rx_wrong_target"] += 1
                return
            marks = [len(lk.outbox) for lk in self.links]
            reply = commands.set_mode_from_message(self, int(msg.custom_mode),
                                                   int(msg.base_mode), t_s)
            self._reply(link, msg, commands.CMD_DO_SET_MODE, reply, marks)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            self._on_param_read(msg, link)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._for_us(msg):
                self._on_param_list(link)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            self._on_param_set(msg)
        elif mid == mavlink.MAVLINK_MSG_ID_PING:
            if msg.target_system == 0 and msg.target_component == 0:     # a ping request
                link.outbox.append(mavlink.MAVLink_ping_message(
                    time_usec=msg.time_usec, seq=msg.seq, target_system=msg.get_srcSystem(),
                    target_component=msg.get_srcComponent()))
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                tc1 = int(max(0.0, t_s - self.boot_offset_s) * 1e6 + 1e-3) * 1000
                link.outbox.append(mavlink.MAVLink_timesync_message(tc1=tc1, ts1=msg.ts1))
        else:
            self.stats["rx_ignored_" + msg.get_type()] += 1

    def _for_us(self, msg) -> bool:
        if target_ok(msg.target_system, msg.target_component, self.sysid, self.compid):
            return True
        self.stats["rx_wrong_target"] += 1
        return False

    def _on_set_attitude_target(self, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        try:
            sp = decode_set_attitude_target(msg, t_s, self.mass_kg, self.g,
                                            self.params.f("MPC_THR_HOVER"), self.thrust_full_n)
        except SetpointRejected as err:
            self.stats["setpoint_rejected_" + err.reason] += 1
            return
        self.stats["setpoints_accepted"] += 1
        self.commander.on_offboard_setpoint(sp)

    def _on_set_position_target(self, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        try:
            sp = decode_position_target(msg, t_s, self.start_enu, self.kin.euler_rad,
                                        self.commander.nav is NavState.OFFBOARD)
        except PositionTargetDropped as err:
            self.stats["position_target_dropped_" + err.reason] += 1
            self.text(Severity.CRITICAL, err.text)      # PX4's mavlink_log_critical
            return
        self.stats["setpoints_accepted"] += 1
        self.stats["position_targets_accepted"] += 1
        self.commander.on_offboard_setpoint(sp)

    def _on_command(self, msg, link: VehicleLink, t_s: float) -> None:
        if not self._for_us(msg):
            return
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        p = [float(v) for v in p]
        marks = [len(lk.outbox) for lk in self.links]
        reply = commands.execute(self, link, int(msg.command), p, t_s)
        self.stats[f"cmd_{int(msg.command)}_result_{int(reply.result)}"] += 1
        self._reply(link, msg, int(msg.command), reply, marks)

    def _reply(self, link: VehicleLink, msg, command: int, reply, marks=None) -> None:
        """Send the requested messages, then the ACK(s), then the STATUSTEXTs of the command.

        That is PX4's order on the wire: the ACK precedes "Armed by external command".
        """
        ack = mavlink.MAVLink_command_ack_message(
            command=command, result=int(reply.result), progress=0, result_param2=0,
            target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())
        for lk, mark in zip(self.links, marks or [len(lk.outbox) for lk in self.links]):
            texts = lk.outbox[mark:]
            del lk.outbox[mark:]
            if lk is link:
                lk.outbox.extend(reply.messages)
                lk.outbox.extend([ack] * reply.ack_count)
            lk.outbox.extend(texts)

    # --- parameters -------------------------------------------------------------------------

    def _param_msg(self, p):
        return mavlink.MAVLink_param_value_message(**param_value_fields(p, len(self.params)))

    def _on_param_read(self, msg, link: VehicleLink) -> None:
        if not self._for_us(msg):
            return
        name = _param_name(msg.param_id)
        if msg.param_index < 0 and name == HASH_CHECK_NAME:
            link.outbox.append(self._hash_msg())
            return
        p = self.params.lookup(name=name) if msg.param_index < 0 else \
            self.params.lookup(index=int(msg.param_index))
        if p is None:
            self.stats["param_unknown"] += 1          # PX4 stays silent
            return
        link.outbox.append(self._param_msg(p))

    def _on_param_list(self, link: VehicleLink) -> None:
        link.param_queue.clear()
        link.param_queue.extend(self._param_msg(p) for p in self.params.all())
        link.param_queue.append(self._hash_msg())

    def _hash_msg(self):
        return mavlink.MAVLink_param_value_message(**hash_check_fields(self.params))

    def _on_param_set(self, msg) -> None:
        if not self._for_us(msg):
            return
        p = self.params.lookup(name=_param_name(msg.param_id))
        if p is None:
            self.stats["param_unknown"] += 1
            return
        value = decode_bytewise(float(msg.param_value), p.param_type)
        if p.param_type is ParamType.REAL32 and not math.isfinite(value):
            self.stats["param_set_rejected_nan"] += 1
        else:
            self.params.set(p.name, value)
            self.stats["param_set"] += 1
        echo = self._param_msg(p)
        for link in self.links:                        # PX4 announces changes on every link
            link.outbox.append(echo)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    return raw.split("\0", 1)[0]
