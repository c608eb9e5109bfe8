"""A scripted PX4 stand-in for companion tests (no sockets, explicit time).

It answers like PX4 SITL did when recorded (docs/notes/offboard.md): HEARTBEAT 1 Hz with
PX4 custom_mode, COMMAND_ACKs (DO_SET_MODE ACKed twice), two-chunk "Arming denied" STATUSTEXT,
byte-wise INT32 parameters, offboard-signal loss failsafe after COM_OF_LOSS_T, NAV_LAND ->
AUTO.LAND, auto-disarm COM_DISARM_LAND after touchdown and return to the user-intended mode,
SET_MESSAGE_INTERVAL on its streams (-1 stops, 0 restores the default, FAILED for HEARTBEAT and
ids it has no stream for, as PX4).
The plant is a point mass moving vertically (enough to tell airborne from landed).

Everything the companion sends is recorded in ``received`` as ``(t_s, message)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion import frames
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import (
    MODE_HOLD,
    MODE_LAND,
    MODE_OFFBOARD,
    MODE_RTL,
    MavLandedState,
    MavParamType,
    MavResult,
    Px4Mode,
)

G = 9.81

# The fake's streams: name -> default period [s] (PX4 onboard rates, GLOBAL_POSITION_INT slower)
_DEFAULT_PERIODS_S: dict[str, float] = {"att": 0.02, "local": 1 / 30, "global": 0.1,
                                        "home": 2.0, "ext": 0.2}
_STREAM_IDS = {31: "att", 32: "local", 33: "global", 242: "home", 245: "ext"}


@dataclass
class Px4Script:
    """What the fake does differently from a healthy PX4."""

    autopilot: int = 12
    mav_type: int = 2
    hover_thrust: float = 0.5
    com_of_loss_t_s: float = 1.0
    com_disarm_land_s: float = 2.0
    arm_result: int = MavResult.ACCEPTED
    arm_text: str = "Arming denied: Resolve system health failures first"
    mode_result: int = MavResult.ACCEPTED
    mode_text: str = "Switching to Offboard is currently not available"
    answer_commands: bool = True
    ready_after_s: float = 0.0          # STANDBY (pre-flight checks pass) after this
    failsafe_at_s: float | None = None  # force "Failsafe activated" -> RTL at this time
    silent_after_s: float | None = None # stop sending anything from this time on
    lat0_deg: float = 47.397742
    lon0_deg: float = 8.545594
    alt0_m: float = 489.4
    north_offset_m: float = 0.0         # position of this vehicle relative to lat0/lon0
    east_offset_m: float = 0.0
    params_extra: dict[str, tuple[float, int]] = field(default_factory=dict)
    # SET_MESSAGE_INTERVAL: None answers like PX4 (ACCEPTED for its streams, FAILED for
    # HEARTBEAT and ids it has no stream for); a MAV_RESULT forces that answer for every one.
    message_interval_result: int | None = None
    answer_message_interval: bool = True  # False: SET_MESSAGE_INTERVAL gets no COMMAND_ACK
    answer_spray: bool = True           # False: DO_SET_ACTUATOR gets no COMMAND_ACK
    arm_acked_unarmed: bool = False     # ACK an arm request ACCEPTED but stay disarmed
    heartbeats_lost_s: tuple[float, float] | None = None   # no HEARTBEAT reaches us in [t0, t1)


class FakePx4:
    """PX4-like vehicle ``sysid`` (component 1); feed bytes in, take bytes out."""

    def __init__(self, sysid: int = 1, script: Px4Script | None = None) -> None:
        self.sysid = sysid
        self.s = script or Px4Script()
        self._codec = codec.Codec(sysid, 1)
        self._parser = codec.Codec(sysid, 1)
        self.out: list[bytes] = []
        self.received: list[tuple[float, Any]] = []
        self.mode = MODE_HOLD
        self.intended_mode = MODE_HOLD
        self.armed = False
        self.z_up_m = 0.0
        self.vz_up_m_s = 0.0
        self.last_setpoint_s = -math.inf
        self.last_thrust = 0.0
        self.landed_since_s: float | None = None
        self.took_off = False
        self.actuator_commands: list[tuple[float, list[float]]] = []
        self.failsafe_done = False
        self.t_s = 0.0
        self._next: dict[str, float] = {}
        self._statustext_id = 0
        self.arm_requests = 0
        self.mode_requests: list[Px4Mode] = []
        # stream name -> period [s] (None: stopped); SET_MESSAGE_INTERVAL changes them
        self.periods: dict[str, float | None] = dict(_DEFAULT_PERIODS_S)
        self.interval_requests: list[tuple[float, int, float]] = []   # (t, msg id, interval us)

    # --- output helpers
    def _send(self, spec: codec.MessageSpec) -> None:
        if self.s.silent_after_s is not None and self.t_s >= self.s.silent_after_s:
            return
        self.out.append(self._codec.encode(spec))

    def statustext(self, severity: int, text: str) -> None:
        """Send ``text`` chunked like PX4 (50-character chunks, shared id)."""
        text = text + "\t"
        self._statustext_id = (self._statustext_id % 65535) + 1
        chunks = [text[i:i + 50] for i in range(0, len(text), 50)]
        for seq, chunk in enumerate(chunks):
            self._send(("statustext", dict(severity=severity, text=chunk.encode(),
                                           id=self._statustext_id if len(chunks) > 1 else 0,
                                           chunk_seq=seq)))

    def _ack(self, command: int, result: int, src: tuple[int, int], times: int = 1) -> None:
        if not self.s.answer_commands:
            return
        for _ in range(times):
            self._send(("command_ack", dict(command=command, result=int(result), progress=0,
                                            result_param2=0, target_system=src[0],
                                            target_component=src[1])))

    def take_output(self) -> bytes:
        """All bytes produced since the last call."""
        data = b"".join(self.out)
        self.out.clear()
        return data

    # --- input
    def receive(self, data: bytes, t_s: float) -> None:
        """Handle bytes from the companion at time ``t_s``."""
        self.t_s = t_s
        for msg in self._parser.parse(data):
            self.received.append((t_s, msg))
            self._handle(msg, t_s)

    def _handle(self, msg: Any, t: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = msg.get_type()
        if mtype == "SET_ATTITUDE_TARGET":
            if msg.target_system in (0, self.sysid) and msg.target_component in (0, 1):
                self.last_setpoint_s = t
                self.last_thrust = msg.thrust
        elif mtype == "PARAM_REQUEST_READ":
            name = codec.param_name(msg.param_id)
            table = {"MPC_THR_HOVER": (self.s.hover_thrust, MavParamType.REAL32),
                     "COM_OF_LOSS_T": (self.s.com_of_loss_t_s, MavParamType.REAL32),
                     "COM_OBL_RC_ACT": (0, MavParamType.INT32),
                     "NAV_RCL_ACT": (2, MavParamType.INT32),
                     "COM_DISARM_LAND": (self.s.com_disarm_land_s, MavParamType.REAL32),
                     "SYS_AUTOSTART": (10040, MavParamType.INT32)}
            table.update(self.s.params_extra)
            if name in table:
                value, ptype = table[name]
                wire = float(value) if ptype == MavParamType.REAL32 else \
                    codec.encode_param_value_bytewise(int(value), ptype)
                self._send(("param_value", dict(param_id=name.encode(), param_value=wire,
                                                param_type=int(ptype), param_count=888,
                                                param_index=1)))
        elif mtype == "COMMAND_LONG":
            if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, 1):
                return
            self._command(msg, src, t)

    def _offboard_signal(self, t: float) -> bool:
        return t - self.last_setpoint_s < self.s.com_of_loss_t_s

    def _command(self, msg: Any, src: tuple[int, int], t: float) -> None:
        cmd = msg.command
        if cmd == codec.MavCmd.DO_SET_MODE:
            mode = Px4Mode(int(msg.param2), int(msg.param3) if math.isfinite(msg.param3) else 0)
            self.mode_requests.append(mode)
            if mode == MODE_OFFBOARD and self.s.mode_result != MavResult.ACCEPTED:
                self.statustext(4, self.s.mode_text)
                self._ack(cmd, self.s.mode_result, src)
                return
            if mode == MODE_OFFBOARD and self.armed and not self._offboard_signal(t):
                self._ack(cmd, MavResult.TEMPORARILY_REJECTED, src)
                return
            self.mode = self.intended_mode = mode
            self._ack(cmd, MavResult.ACCEPTED, src, times=2)
        elif cmd == codec.MavCmd.COMPONENT_ARM_DISARM:
            if round(msg.param1) == 1:
                self.arm_requests += 1
                ok = (self.s.arm_result == MavResult.ACCEPTED and self.t_s >= self.s.ready_after_s
                      and (self.mode != MODE_OFFBOARD or self._offboard_signal(t)))
                if not ok:
                    self.statustext(2, self.s.arm_text)
                    self._ack(cmd, MavResult.TEMPORARILY_REJECTED
                              if self.s.arm_result == MavResult.ACCEPTED else self.s.arm_result,
                              src)
                    return
                if self.s.arm_acked_unarmed:
                    self._ack(cmd, MavResult.ACCEPTED, src)
                    return
                self.armed = True
                self.took_off = False
                self.statustext(6, "Armed by external command")
                self._ack(cmd, MavResult.ACCEPTED, src)
            else:
                if self.z_up_m > 0.1:
                    self.statustext(2, "Disarming denied: not landed")
                    self._ack(cmd, MavResult.TEMPORARILY_REJECTED, src)
                    return
                self._disarm("Disarmed by external command")
                self._ack(cmd, MavResult.ACCEPTED, src)
        elif cmd == codec.MavCmd.NAV_LAND:
            self.mode = MODE_LAND
            self.statustext(6, "Landing at current position")
            self._ack(cmd, MavResult.ACCEPTED, src)
        elif cmd == codec.MavCmd.SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(msg.param1), msg.param2
            self.interval_requests.append((t, msg_id, interval_us))
            if not self.s.answer_message_interval:
                return
            if self.s.message_interval_result is not None:
                self._ack(cmd, self.s.message_interval_result, src)
                return
            name = _STREAM_IDS.get(msg_id)
            if name is None or not math.isfinite(interval_us) or \
                    any(getattr(msg, f"param{k}") != 0 for k in (3, 4, 7)):
                self._ack(cmd, MavResult.FAILED, src)
                return
            self.periods[name] = (None if interval_us < 0 else _DEFAULT_PERIODS_S[name]
                                  if interval_us == 0 else interval_us * 1e-6)
            self._next[name] = t
            self._ack(cmd, MavResult.ACCEPTED, src)
        elif cmd == codec.MavCmd.REQUEST_MESSAGE:
            if int(msg.param1) == 242:
                self._home()
            self._ack(cmd, MavResult.ACCEPTED, src)
        elif cmd == codec.MavCmd.DO_SET_ACTUATOR:
            # PX4 Commander answers it unconditionally; the values drive the outputs of
            # "Peripheral via Actuator Set 1..6"
            self.actuator_commands.append((t, [getattr(msg, f"param{k}") for k in range(1, 8)]))
            if self.s.answer_spray:
                self._ack(cmd, MavResult.ACCEPTED, src)
        else:
            self._ack(cmd, MavResult.UNSUPPORTED, src)

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.statustext(6, text)
        self.mode = self.intended_mode      # PX4 returns to the user-intended mode

    # --- time
    def _due(self, name: str, period_s: float | None, t: float) -> bool:
        if period_s is None:
            return False
        nxt = self._next.get(name, 0.0)
        if t + 1e-9 >= nxt:
            self._next[name] = max(nxt + period_s, t)
            return True
        return False

    def tick(self, t_s: float) -> None:
        """Advance the plant and emit the telemetry due at ``t_s``."""
        dt = max(0.0, t_s - self.t_s)
        self.t_s = t_s
        self._physics(dt, t_s)
        if self._due("hb", 1.0, t_s):
            self._heartbeat()
        if self._due("att", self.periods["att"], t_s):
            q = frames.q_flu2enu_to_q_frd2ned(frames.euler_zyx_to_quat(0, 0, 0))
            self._send(("attitude_quaternion", dict(
                time_boot_ms=int(t_s * 1000), q1=q[0], q2=q[1], q3=q[2], q4=q[3], rollspeed=0.0,
                pitchspeed=0.0, yawspeed=0.0, repr_offset_q=[0.0, 0.0, 0.0, 0.0])))
        if self._due("local", self.periods["local"], t_s):
            self._send(("local_position_ned", dict(
                time_boot_ms=int(t_s * 1000), x=0.0, y=0.0, z=-self.z_up_m, vx=0.0, vy=0.0,
                vz=-self.vz_up_m_s)))
        if self._due("global", self.periods["global"], t_s):
            lat, lon, alt = frames.enu_to_geodetic(
                [self.s.east_offset_m, self.s.north_offset_m, self.z_up_m],
                self.s.lat0_deg, self.s.lon0_deg, self.s.alt0_m)
            self._send(("global_position_int", dict(
                time_boot_ms=int(t_s * 1000), lat=int(round(lat * 1e7)), lon=int(round(lon * 1e7)),
                alt=int(alt * 1000), relative_alt=int(self.z_up_m * 1000), vx=0, vy=0,
                vz=int(-self.vz_up_m_s * 100), hdg=9000)))
        if self._due("home", self.periods["home"], t_s):
            self._home()
        if self._due("ext", self.periods["ext"], t_s):
            ls = MavLandedState.IN_AIR if self.z_up_m > 0.05 else MavLandedState.ON_GROUND
            self._send(("extended_sys_state", dict(vtol_state=0, landed_state=int(ls))))

    def _home(self) -> None:
        lat, lon, alt = frames.enu_to_geodetic(
            [self.s.east_offset_m, self.s.north_offset_m, 0.0],
            self.s.lat0_deg, self.s.lon0_deg, self.s.alt0_m)
        self._send(("home_position", dict(
            latitude=int(lat * 1e7), longitude=int(lon * 1e7), altitude=int(alt * 1000),
            x=0.0, y=0.0, z=0.0, q=[1.0, 0.0, 0.0, 0.0], approach_x=0.0, approach_y=0.0,
            approach_z=0.0, time_usec=0)))

    def _heartbeat(self) -> None:
        lost = self.s.heartbeats_lost_s
        if lost is not None and lost[0] <= self.t_s < lost[1]:
            return
        base = 1 | (128 if self.armed else 0)
        if self.armed:
            status = 4
        elif self.t_s >= self.s.ready_after_s and self.mode != MODE_OFFBOARD:
            status = 3
        elif self.mode == MODE_OFFBOARD and self._offboard_signal(self.t_s):
            status = 3
        else:
            status = 0
        self._send(("heartbeat", dict(type=self.s.mav_type, autopilot=self.s.autopilot,
                                      base_mode=base, custom_mode=self.mode.custom_mode,
                                      system_status=status, mavlink_version=3)))

    def _physics(self, dt: float, t: float) -> None:
        if self.armed and self.mode == MODE_OFFBOARD and not self._offboard_signal(t):
            self._failsafe("No offboard signal")
        if self.armed and self.s.failsafe_at_s is not None and t >= self.s.failsafe_at_s \
                and not self.failsafe_done and self.mode == MODE_OFFBOARD:
            self._failsafe("Battery critical")
        if not self.armed:
            self.vz_up_m_s = 0.0
            return
        if self.mode == MODE_OFFBOARD:
            acc = G * (self.last_thrust / self.s.hover_thrust - 1.0) - 0.5 * self.vz_up_m_s
            self.vz_up_m_s += acc * dt
        elif self.mode in (MODE_LAND, MODE_RTL):
            self.vz_up_m_s = -1.5
        else:
            self.vz_up_m_s = 0.0
        self.z_up_m += self.vz_up_m_s * dt
        if self.z_up_m > 0.3:
            self.took_off = True
        if self.z_up_m <= 0.0:
            self.z_up_m = 0.0
            self.vz_up_m_s = max(0.0, self.vz_up_m_s)
            if self.took_off:
                if self.landed_since_s is None:
                    self.landed_since_s = t
                    self.statustext(6, "Landing detected")
                elif t - self.landed_since_s >= self.s.com_disarm_land_s:
                    self.landed_since_s = None
                    self._disarm("Disarmed by landing")
        else:
            self.landed_since_s = None

    def _failsafe(self, why: str) -> None:
        self.failsafe_done = True
        self.statustext(4, why)
        self.statustext(2, "Failsafe activated")
        self.mode = MODE_RTL


class PipeLink:
    """In-memory stand-in for :class:`companion.transport.link.MavLink` (same duck type).

    ``poll`` advances the fake vehicles to the current clock time and returns what they sent;
    ``send`` delivers straight to every vehicle on the link.
    """

    def __init__(self, vehicles: list[FakePx4], clock: Any, url: str = "pipe:test",
                 source_system: int = 250, source_component: int = 191) -> None:
        self.vehicles = vehicles
        self.clock = clock
        self.url = url
        self.source_system = source_system
        self._codec = codec.Codec(source_system, source_component)
        self._parser = codec.Codec(0, 0)
        self.sent: list[tuple[float, codec.MessageSpec]] = []
        self.seen_systems: dict[int, set[int]] = {}
        self.is_open = False
        self._next_hb = None

    def connect(self) -> "PipeLink":
        self.is_open = True
        return self

    def close(self) -> None:
        self.is_open = False

    def send(self, spec: codec.MessageSpec) -> None:
        now = self.clock.now_s()
        self.sent.append((now, spec))
        data = self._codec.encode(spec)
        for v in self.vehicles:
            v.receive(data, now)

    def service(self, now_s: float) -> None:
        if self._next_hb is None or now_s >= self._next_hb:
            self.send(codec.encode_heartbeat_companion())
            self._next_hb = now_s + 1.0

    def poll(self) -> list[Any]:
        now = self.clock.now_s()
        data = b""
        for v in self.vehicles:
            v.tick(now)
            data += v.take_output()
        msgs = self._parser.parse(data)
        for m in msgs:
            self.seen_systems.setdefault(m.get_srcSystem(), set()).add(m.get_srcComponent())
        return msgs

    def sent_names(self) -> list[str]:
        """Names of the specs sent, in order."""
        return [s[0] for _, s in self.sent]
