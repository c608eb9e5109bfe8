"""Per-vehicle offboard lifecycle: an explicit state machine that encodes PX4's rules.

::

    CONNECTING -> CHECKING -> WAIT_POSITION -> STREAMING -(proceed)-> OFFBOARD_REQUESTED
        -> ARMING -> FLYING -> LANDING -> LANDED
    any pre-flight failure            -> ABORTED   (nothing armed; out of Offboard)
    refusal in OFFBOARD_REQUESTED/ARMING, abort on the ground -> SAFING -> ABORTED
    PX4 leaves Offboard in flight     -> FAILSAFE -> LANDED (failure recorded)
    hold request (other vehicle lost) -> HOLDING (PX4 Hold) -> LANDING on request

Rules (``docs/notes/offboard.md``: PX4's offboard rules and what PX4 SITL was recorded doing):

* the vehicle must report ``autopilot`` PX4 (12) and ``type`` quadrotor (2), not be armed, and
  have ``MPC_THR_HOVER`` in (0, 1) (INT32 parameters are decoded byte-wise);
* setpoints stream for at least ``stream_before_offboard_s`` *and* ``min_setpoints`` messages
  before DO_SET_MODE(OFFBOARD) is sent; the lifecycle then waits in STREAMING until the caller
  says :meth:`proceed` (so a fleet arms only when every vehicle passed its checks);
* every command is retried until its COMMAND_ACK (``ack_timeout_s`` x ``command_retries``) and is
  then confirmed by the state the vehicle reports in its HEARTBEAT (mode / armed flag);
  a refusal becomes :class:`OffboardRejectedError` with PX4's STATUSTEXT reason;
* a failed mode switch or arm never carries on: disarm if on the ground, Land if airborne, and
  the stream continues until a HEARTBEAT shows the vehicle out of Offboard.

The class does no I/O of its own: it sends through an injected :class:`Sender`, reads time from
an injected :class:`Clock`, and is fed messages with :meth:`on_message` and ticks with
:meth:`step` / :meth:`stream`.  Errors are *recorded* (:attr:`failure`) so that one vehicle's
refusal does not stop the loop that keeps the others safe; the runner reports them.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from companion import frames
from companion.errors import (
    CompanionError,
    LinkTimeoutError,
    OffboardRejectedError,
    VehicleCheckError,
)
from companion.transport import mavlink_codec as codec
from companion.transport.clock import Clock
from companion.transport.link import Sender
from companion.transport.mavlink_codec import (
    MODE_HOLD,
    MODE_LAND,
    MODE_OFFBOARD,
    MavAutopilot,
    MavCmd,
    MavLandedState,
    MavModeFlag,
    MavResult,
    MavSeverity,
    MavState,
    MavType,
    MessageSpec,
    Px4Mode,
    StatusText,
)
from companion.transport.signing import Verdict, ticks_from_unix

MAV_SYS_STATUS_PREARM_CHECK = 0x10000000


class Phase(enum.Enum):
    """Lifecycle states."""

    CONNECTING = "connecting"
    CHECKING = "checking"
    WAIT_POSITION = "wait_position"
    STREAMING = "streaming"
    OFFBOARD_REQUESTED = "offboard_requested"
    ARMING = "arming"
    FLYING = "flying"
    HOLDING = "holding"
    LANDING = "landing"
    FAILSAFE = "failsafe"
    SAFING = "safing"
    LANDED = "landed"
    ABORTED = "aborted"


TERMINAL_PHASES = frozenset({Phase.LANDED, Phase.ABORTED})
PREFLIGHT_PHASES = frozenset({Phase.CONNECTING, Phase.CHECKING, Phase.WAIT_POSITION,
                              Phase.STREAMING})

#: Parameters read in CHECKING, with PX4 defaults used (with a warning) if one is not answered.
PARAMS_READ: dict[str, float | None] = {
    "MPC_THR_HOVER": None,         # required
    "COM_OF_LOSS_T": 1.0,
    "COM_OBL_RC_ACT": 0,
    "NAV_RCL_ACT": 2,
    "COM_DISARM_LAND": 2.0,
}

#: Telemetry the companion asks for in CHECKING with SET_MESSAGE_INTERVAL, as
#: ``(message id, rate [Hz])``; rate 0 stops the stream.  Sent in this order, one command at a
#: time (COMMAND_ACK carries no message id, so two 511s in flight cannot be told apart).
#: PX4's ``onboard`` defaults send ~1000 messages/s per vehicle (ATTITUDE alone 100 Hz), of
#: which the companion reads ~120; parsing the rest in Python cost it its setpoint rate at
#: sim_bridge's --speed 10 and with 20 vehicles (docs/notes/offboard.md, "Telemetry rates").
#: Streams are per MAVLink instance on PX4: this changes the companion's link only (TELEM2 /
#: the offboard UDP port), never the GCS's.
DEFAULT_STREAM_RATES_HZ: tuple[tuple[int, float], ...] = (
    # used -- state_estimate.py and this module:
    (31, 50.0),   # ATTITUDE_QUATERNION: attitude + body rates for the 100 Hz controller and the
                  # tilt check; PX4's onboard default (its attitude loop does the fast part)
    (32, 50.0),   # LOCAL_POSITION_NED: position + velocity, acceleration by differencing the
                  # velocity (50 Hz > 30 Hz default: half the differencing noise bandwidth)
    (33, 10.0),   # GLOBAL_POSITION_INT: only the local->mission alignment before take-off
                  # (25 pairs averaged) and the position-valid check; 50 Hz default wasted
    (245, 5.0),   # EXTENDED_SYS_STATE: landed_state (take-off / touchdown), PX4 default
    (1, 2.0),     # SYS_STATUS: the pre-arm-check bit while waiting, battery
    (242, 0.5),   # HOME_POSITION: home valid (also requested once with REQUEST_MESSAGE)
    # not used -- stopped (ids in the order of their default rate; a vehicle without one of
    # them answers FAILED, which only means there is nothing to stop):
    (30, 0.0),    # ATTITUDE (100 Hz; the quaternion has the same information)
    (105, 0.0),   # HIGHRES_IMU (50 Hz)
    (331, 0.0),   # ODOMETRY (30 Hz)
    (65, 0.0),    # RC_CHANNELS (20 Hz with an RC receiver)
    (83, 0.0),    # ATTITUDE_TARGET (10 Hz echo of our setpoint)
    (85, 0.0),    # POSITION_TARGET_LOCAL_NED (10 Hz)
    (87, 0.0),    # POSITION_TARGET_GLOBAL_INT (10 Hz)
    (36, 0.0),    # SERVO_OUTPUT_RAW (10 Hz)
    (141, 0.0),   # ALTITUDE (10 Hz)
    (74, 0.0),    # VFR_HUD (10 Hz)
    (132, 0.0),   # DISTANCE_SENSOR (10 Hz)
    (62, 0.0),    # NAV_CONTROLLER_OUTPUT (10 Hz)
    (24, 0.0),    # GPS_RAW_INT (8 Hz .. unlimited)
)
# Left alone: HEARTBEAT (PX4 refuses to change it), TIMESYNC (the VehicleClock uses it),
# STATUSTEXT / COMMAND_ACK / PARAM_VALUE (not streams) and the 0.3-1 Hz housekeeping streams.

_ATTITUDE_ID = 30


def lockstep_stream_rates(rates: tuple[tuple[int, float], ...]) -> tuple[tuple[int, float], ...]:
    """``rates`` without the change to ATTITUDE: a lockstep companion's clock needs a stamped
    message in *every* control period, and PX4's / sim_bridge's 100 Hz ATTITUDE on the plant's
    10 ms grid is that message (a rate set later would start on the grid of the command)."""
    return tuple((mid, hz) for mid, hz in rates if mid != _ATTITUDE_ID)


@dataclass(frozen=True, slots=True)
class LifecycleConfig:
    """Timing and behaviour of one vehicle's lifecycle [s are clock seconds]."""

    mass_kg: float
    gravity_m_s2: float = 9.8
    setpoint_rate_hz: float = 100.0
    connect_timeout_s: float = 10.0
    param_timeout_s: float = 1.0
    param_retries: int = 5
    position_timeout_s: float = 30.0
    home_request_after_s: float = 2.5
    require_ready: bool = True            # wait for STANDBY / PREARM_CHECK before Offboard
    stream_before_offboard_s: float = 1.0
    min_setpoints: int = 0                # 0: one second's worth at setpoint_rate_hz
    ack_timeout_s: float = 1.0
    command_retries: int = 3
    confirm_timeout_s: float = 3.0        # HEARTBEAT is 1 Hz; observed mode echo 0.6 s
    reason_grace_s: float = 0.3           # wait this long after a refusal for its STATUSTEXT
    link_timeout_s: float = 1.5           # no message for this long: link silent
    land_timeout_s: float = 90.0
    hover_thrust_override: float | None = None
    land_on_px4_failsafe: bool = True     # Land rather than PX4's Return (RTL crosses formations)
    # Lockstep plants (``sim_bridge --lockstep-strict``) advance one control period per
    # setpoint: stream in every phase, from the first tick to the end of the flight.  PX4 only
    # applies SET_ATTITUDE_TARGET in Offboard; elsewhere it is the (harmless) proof of life.
    stream_always: bool = False
    # Telemetry set-up in CHECKING (SET_MESSAGE_INTERVAL, see DEFAULT_STREAM_RATES_HZ): off
    # leaves the vehicle's own rates.  A refusal only warns; no ACK skips the rest.
    configure_streams: bool = True
    stream_rates_hz: tuple[tuple[int, float], ...] = DEFAULT_STREAM_RATES_HZ
    restore_streams_on_exit: bool = True  # interval 0 (default rate) for each changed stream
    # MAVLink 2 signing.  ``signing_key``: the links sign with it, and the lifecycle warns when
    # the vehicle's HEARTBEAT is not signed with it (a vehicle that does not sign does not check
    # either: PX4 without signing, or not provisioned).  ``provision_signing``: first send
    # SETUP_SIGNING with that key, and go on only once a HEARTBEAT signed with it arrives.
    signing_key: Any = None
    provision_signing: bool = False
    provision_period_s: float = 1.0       # SETUP_SIGNING resent this often ...
    provision_tries: int = 5              # ... this many times before the vehicle is refused
    # The spray boom (mission ``spray`` section): switched with the mission's MAVLink command
    # while FLYING (``set_spray``), off first whenever the vehicle leaves FLYING.
    spray: Any = None                     # companion.mission.schema.SprayConfig or None

    def __post_init__(self) -> None:
        if not (self.mass_kg > 0 and self.gravity_m_s2 > 0):
            raise ValueError("mass_kg and gravity_m_s2 must be > 0")
        if not 2.0 <= self.setpoint_rate_hz <= 250.0:
            raise ValueError(f"setpoint_rate_hz {self.setpoint_rate_hz} outside [2, 250] Hz "
                             "(PX4 needs >= 2 Hz; the companion supports up to 250 Hz)")
        if self.provision_signing and self.signing_key is None:
            raise ValueError("provision_signing needs a signing_key")
        for mid, hz in self.stream_rates_hz:
            if int(mid) == 0:
                raise ValueError("stream_rates_hz: HEARTBEAT (0) cannot be configured "
                                 "(PX4 answers FAILED)")
            if not (math.isfinite(hz) and hz >= 0.0):
                raise ValueError(f"stream_rates_hz: rate {hz!r} of message {mid} must be >= 0 Hz")

    @property
    def required_setpoints(self) -> int:
        """Setpoints to stream before the Offboard request."""
        if self.min_setpoints > 0:
            return self.min_setpoints
        return max(1, math.ceil(self.stream_before_offboard_s * self.setpoint_rate_hz))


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
    last_local_s: float = -math.inf
    global_seen: bool = False
    last_global_s: float = -math.inf
    home_seen: bool = False
    q_frd2ned: tuple[float, float, float, float] | None = None   # last ATTITUDE_QUATERNION q
    statustexts: list[StatusText] = field(default_factory=list)
    _yaw_cache: tuple[Any, float] = (None, 0.0)

    @property
    def yaw_enu_rad(self) -> float:
        """Yaw [rad; ENU, from East CCW] of the last ATTITUDE_QUATERNION (0 before one);
        computed when asked (the safe setpoints), not per message."""
        q = self.q_frd2ned
        if q is None:
            return 0.0
        if self._yaw_cache[0] is not q:
            yaw = frames.quat_to_euler_zyx(frames.q_frd2ned_to_q_flu2enu(np.array(q)))[2]
            self._yaw_cache = (q, float(yaw))
        return self._yaw_cache[1]

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MavModeFlag.SAFETY_ARMED)

    @property
    def mode(self) -> Px4Mode:
        return Px4Mode.from_custom_mode(self.custom_mode)


class _Cmd:
    """One command in flight: retried until ACK, then confirmed by reported state."""

    def __init__(self, origin: str, command: MavCmd, make_spec: Callable[[int], MessageSpec],
                 confirm: Callable[[], bool], now_s: float) -> None:
        self.origin = origin
        self.command = int(command)
        self.make_spec = make_spec
        self.confirm = confirm
        self.started_s = now_s
        self.sent_s = -math.inf
        self.attempts = 0
        self.acked_s: float | None = None
        self.rejected: tuple[int, float] | None = None    # (result, t)
        self.wait_reason = True                 # wait reason_grace_s for a STATUSTEXT on refusal
        self.done = False
        self.error: OffboardRejectedError | None = None


class VehicleLifecycle:
    """State machine of one vehicle (see module docstring).

    Parameters
    ----------
    vehicle_id : mission id ("uav1"), used in messages.
    sysid, compid : the vehicle's MAVLink ids (autopilot component, normally 1).
    sender : where to send (a :class:`~companion.transport.link.MavLink` or a fake).
    clock : time source.
    config : :class:`LifecycleConfig`.
    """

    def __init__(self, vehicle_id: str, sysid: int, compid: int, sender: Sender, clock: Clock,
                 config: LifecycleConfig) -> None:
        self.vehicle_id = vehicle_id
        self.sysid = int(sysid)
        self.compid = int(compid)
        self._sender = sender
        self._clock = clock
        self.config = config
        self.phase = Phase.CONNECTING
        self.status = VehicleStatus()
        self.params: dict[str, float | int] = {}
        self.hover_thrust: float | None = None
        self.warnings: list[str] = []
        self.failure: CompanionError | None = None
        self.end_reason: str | None = None
        self.history: list[tuple[float, Phase]] = []
        self.setpoints_sent = 0
        self._statustext = codec.StatusTextAssembler()
        self._t_start: float | None = None
        self._t_phase = 0.0
        self._t_stream_start: float | None = None
        self._stream_count_at_start = 0
        self._proceed = False
        self._cmd: _Cmd | None = None
        self._param_sent: dict[str, tuple[float, int]] = {}
        self._home_requested_s = -math.inf
        self._offboard_requested = False
        self._left_offboard_after_s: float | None = None   # stream until a HB newer than this
        self._out_of_offboard = False
        self._on_ground_since_s: float | None = None
        self._disarm_sent_s = -math.inf
        self._land_started_s: float | None = None
        self._arm_local_z: float | None = None
        self._arm_sent = False
        self._disarm_done = False
        self._hold_sent_s = -math.inf
        self._safing_action_s = -math.inf
        #: SET_MESSAGE_INTERVAL outcome per message id: "accepted", "no such stream" or a
        #: MAV_RESULT name (see :meth:`_service_streams`).
        self.stream_results: dict[int, str] = {}
        self._streams_todo: list[tuple[int, float]] | None = None   # None: not started
        self._stream_cmd: tuple[int, float] | None = None
        self._streams_done = False
        self._params_ok = False
        self._streams_restored = False
        self._setup_signing_sent: list[float] = []     # clock times SETUP_SIGNING was sent
        self._signing_warned = False
        self.spray = None
        if config.spray is not None:
            from companion.offboard.spray_channel import SprayChannel

            self.spray = SprayChannel(self.sysid, self.compid, config.spray, sender,
                                      config.ack_timeout_s, config.command_retries)

    # ----------------------------------------------------------------------------------------
    # public interface
    @property
    def terminal(self) -> bool:
        """True in LANDED / ABORTED."""
        return self.phase in TERMINAL_PHASES

    @property
    def ready(self) -> bool:
        """In STREAMING with the required stream, waiting for :meth:`proceed`."""
        return self.phase is Phase.STREAMING and self._stream_ok(self._clock.now_s())

    @property
    def in_offboard(self) -> bool:
        """The last HEARTBEAT shows Offboard."""
        return self.status.heartbeat_count > 0 and self.status.mode == MODE_OFFBOARD

    @property
    def wants_setpoints(self) -> bool:
        """Setpoints must be sent this tick (before the request, and until out of Offboard)."""
        if self.config.stream_always:
            return True
        if self.phase in (Phase.STREAMING, Phase.OFFBOARD_REQUESTED, Phase.ARMING, Phase.FLYING):
            return True
        if self.phase in (Phase.LANDING, Phase.FAILSAFE, Phase.SAFING, Phase.HOLDING):
            return self._offboard_requested and not self._out_of_offboard
        if self.phase is Phase.ABORTED and self._offboard_requested:
            return not self._out_of_offboard
        return False

    @property
    def airborne(self) -> bool:
        """Best knowledge of whether the vehicle is off the ground."""
        ls = self.status.landed_state
        if ls in (MavLandedState.IN_AIR, MavLandedState.TAKEOFF, MavLandedState.LANDING):
            return True
        if ls == MavLandedState.ON_GROUND:
            return False
        if not self.status.armed or self.status.local_ned_m is None:
            return False
        z0 = self._arm_local_z if self._arm_local_z is not None else 0.0
        return (z0 - float(self.status.local_ned_m[2])) > 0.3

    def proceed(self) -> None:
        """Allow the Offboard request once the stream has run long enough."""
        self._proceed = True

    def request_land(self, reason: str) -> None:
        """End the flight safely: Land if airborne, disarm + leave Offboard if on the ground."""
        if self.end_reason is None:
            self.end_reason = reason
        now = self._clock.now_s()
        if self.phase in PREFLIGHT_PHASES:
            self._set_phase(Phase.ABORTED, now)
        elif self.phase in (Phase.OFFBOARD_REQUESTED, Phase.ARMING):
            self._enter_safing(now)
        elif self.phase in (Phase.FLYING, Phase.HOLDING):
            if self.airborne:
                self._enter_landing(now)
            else:
                self._enter_safing(now)
        elif self.phase is Phase.FAILSAFE and not self._cmd:
            self._enter_landing(now)

    def request_hold(self, reason: str) -> None:
        """Switch a flying vehicle to PX4 Hold (hover in place under PX4 position control)."""
        if self.phase is not Phase.FLYING:
            if self.phase not in (Phase.HOLDING, Phase.LANDING, Phase.FAILSAFE, Phase.SAFING,
                                  *TERMINAL_PHASES):
                self.request_land(reason)
            return
        if self.end_reason is None:
            self.end_reason = reason
        now = self._clock.now_s()
        self._set_phase(Phase.HOLDING, now)
        self._start_cmd("set_mode HOLD", MavCmd.DO_SET_MODE,
                        lambda c: codec.encode_set_mode(self.sysid, self.compid, MODE_HOLD, c),
                        lambda: self._hb_after_ack() and self.status.mode == MODE_HOLD, now)

    def set_spray(self, on: bool) -> None:
        """The gate's boom state for this tick (acted on only while FLYING)."""
        if self.spray is not None and self.phase is Phase.FLYING:
            self.spray.want(on, self._clock.now_s())

    def link_silent(self, now_s: float) -> bool:
        """No message from this vehicle for ``link_timeout_s`` (after it was heard)."""
        return (self.status.heartbeat_count > 0
                and now_s - self.status.last_message_s > self.config.link_timeout_s)

    # ----------------------------------------------------------------------------------------
    # input
    def on_message(self, msg: Any) -> None:
        """Feed one received message (messages of other systems are ignored)."""
        if msg.get_srcSystem() != self.sysid:
            return
        now = self._clock.now_s()
        st = self.status
        st.last_message_s = now
        mtype = msg.get_type()
        # the 50 Hz streams first: this runs for every message of the vehicle
        if mtype == "ATTITUDE_QUATERNION":
            q1, q2, q3, q4 = msg.q1, msg.q2, msg.q3, msg.q4
            n2 = q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4
            if math.isfinite(n2) and n2 > 0.25:                  # finite, norm > 0.5
                st.q_frd2ned = (q1, q2, q3, q4)
        elif mtype == "LOCAL_POSITION_NED":
            x, y, z = msg.x, msg.y, msg.z
            if math.isfinite(x + y + z):
                st.local_ned_m = (x, y, z)
                st.last_local_s = now
        elif mtype == "GLOBAL_POSITION_INT":
            if msg.lat != 0 or msg.lon != 0:
                st.global_seen = True
                st.last_global_s = now
        elif mtype == "HEARTBEAT":
            if msg.get_srcComponent() != self.compid:
                return
            st.autopilot, st.mav_type = msg.autopilot, msg.type
            st.base_mode, st.custom_mode = msg.base_mode, msg.custom_mode
            st.system_status = msg.system_status
            st.heartbeat_count += 1
            st.last_heartbeat_s = now
            st.heartbeat_signed = getattr(msg, "signature_verdict", None) is Verdict.OK
            if self._left_offboard_after_s is not None and now > self._left_offboard_after_s \
                    and st.mode != MODE_OFFBOARD:
                self._out_of_offboard = True
        elif mtype == "COMMAND_ACK":
            if self.spray is not None and self.spray.on_ack(msg, now):
                return
            self._on_ack(msg, now)
        elif mtype == "STATUSTEXT":
            for text in self._statustext.feed(now, msg.get_srcSystem(), msg.get_srcComponent(),
                                              msg.severity, msg.text, getattr(msg, "id", 0),
                                              getattr(msg, "chunk_seq", 0)):
                st.statustexts.append(text)
                del st.statustexts[:-50]
        elif mtype == "PARAM_VALUE":
            name = codec.param_name(msg.param_id)
            if name in PARAMS_READ:
                try:
                    value = codec.decode_param_value(msg.param_value, msg.param_type)
                except ValueError:              # a MAV_PARAM_TYPE PX4 never sends: ignore
                    return
                if math.isfinite(value):        # int() of NaN / inf would raise in CHECKING
                    self.params[name] = value
        elif mtype == "HOME_POSITION":
            st.home_seen = True
        elif mtype == "EXTENDED_SYS_STATE":
            st.landed_state = msg.landed_state
        elif mtype == "SYS_STATUS":
            st.sensors_health = msg.onboard_control_sensors_health

    # ----------------------------------------------------------------------------------------
    # output
    def stream(self, thrust_n: float | None = None, euler_d_rad: Any = None) -> MessageSpec | None:
        """Send this tick's SET_ATTITUDE_TARGET if one is due; return it (or None).

        In FLYING the caller's command (collective thrust [N], desired (roll, pitch, yaw)
        [rad; body FLU in ENU]) is sent.  Otherwise (before take-off, or while PX4 is taking over)
        the lifecycle streams its own safe setpoint: level attitude at the current yaw with
        hover thrust if airborne, zero thrust on the ground.
        """
        if not self.wants_setpoints:
            return None
        now = self._clock.now_s()
        hover = self.hover_thrust if self.hover_thrust is not None else 0.5
        if self.phase is Phase.FLYING and thrust_n is not None and euler_d_rad is not None:
            thrust_norm = codec.normalize_thrust(thrust_n, hover, self.config.mass_kg,
                                                 self.config.gravity_m_s2)
            euler = tuple(float(a) for a in euler_d_rad)
        else:
            thrust_norm = hover if self.airborne else 0.0
            euler = (0.0, 0.0, self.status.yaw_enu_rad)
        stamp = getattr(self._clock, "stamp_ms", None)
        t_boot_ms = stamp(now) if stamp is not None else int(now * 1000.0)
        spec = codec.encode_attitude_target(t_boot_ms, self.sysid, self.compid,
                                            thrust_norm, euler_enu_flu_rad=euler)
        self._sender.send(spec)
        if self._t_stream_start is None:
            self._t_stream_start = now
            self._stream_count_at_start = self.setpoints_sent
        self.setpoints_sent += 1
        return spec

    def step(self) -> None:
        """Advance timers and the state machine (call every tick)."""
        now = self._clock.now_s()
        if self._t_start is None:
            self._t_start = now
            self._t_phase = now
            self.history.append((now, self.phase))
        handler = getattr(self, f"_step_{self.phase.name.lower()}")
        handler(now)
        if self._cmd is not None and not self._cmd.done:
            self._service_cmd(now)
        if self.spray is not None:
            self.spray.service(now)

    # ----------------------------------------------------------------------------------------
    # phase handlers
    def _step_connecting(self, now: float) -> None:
        if self.status.heartbeat_count > 0:
            if self.config.provision_signing and not self._provisioned(now):
                return
            self._set_phase(Phase.CHECKING, now)
            self._step_checking(now)
        elif now - self._t_phase > self.config.connect_timeout_s:
            self._fail(LinkTimeoutError(f"HEARTBEAT from component {self.compid}",
                                        self.config.connect_timeout_s, system_id=self.sysid), now)

    def _provisioned(self, now: float) -> bool:
        """SETUP_SIGNING before anything else; True once the vehicle signs with our key."""
        if self.status.heartbeat_signed:
            return True
        sent = self._setup_signing_sent
        cfg = self.config
        if sent and now - sent[-1] < cfg.provision_period_s:
            return False
        if len(sent) >= cfg.provision_tries:
            self._fail(VehicleCheckError(
                self.vehicle_id, "signing",
                f"system {self.sysid} sent no HEARTBEAT signed with our key after {len(sent)} "
                "SETUP_SIGNING: it does not sign (PX4 without MAVLink signing) or refused the key "
                "(PX4 accepts SETUP_SIGNING only over USB; docs/deployment.md)"), now)
            return False
        # The spec's initial timestamp: our wall time (the vehicle then rejects anything older
        # than a minute before it).
        self._sender.send(codec.encode_setup_signing(
            self.sysid, self.compid, cfg.signing_key.secret, ticks_from_unix(time.time())))
        sent.append(now)
        return False

    def _step_checking(self, now: float) -> None:
        st = self.status
        if not self._param_sent:     # first tick in CHECKING: identity checks
            if self.config.signing_key is not None and not st.heartbeat_signed \
                    and not self._signing_warned:
                self._signing_warned = True
                self.warnings.append(
                    f"system {self.sysid} does not sign its messages with our key, so it "
                    "probably does not check ours either: signing protects nothing on this "
                    "vehicle (provision it: --provision-signing, docs/deployment.md)")
            if st.autopilot != MavAutopilot.PX4:
                return self._fail(VehicleCheckError(
                    self.vehicle_id, "autopilot",
                    f"system {self.sysid} reports autopilot "
                    f"{_enum_name(MavAutopilot, st.autopilot)}"
                    f", expected PX4 ({int(MavAutopilot.PX4)})"), now)
            if st.mav_type != MavType.QUADROTOR:
                return self._fail(VehicleCheckError(
                    self.vehicle_id, "vehicle type",
                    f"system {self.sysid} reports MAV_TYPE {_enum_name(MavType, st.mav_type)}, "
                    f"expected QUADROTOR ({int(MavType.QUADROTOR)})"), now)
            if st.armed:
                return self._fail(VehicleCheckError(
                    self.vehicle_id, "armed", f"system {self.sysid} is already armed "
                    f"(mode {st.mode}); the companion only takes over disarmed vehicles"), now)
        if self._params_ok:
            self._service_streams(now)
            if self._streams_done:
                self._set_phase(Phase.WAIT_POSITION, now)
            return
        for name in PARAMS_READ:
            if name in self.params:
                continue
            sent_s, n = self._param_sent.get(name, (-math.inf, 0))
            if now - sent_s >= self.config.param_timeout_s:
                if n >= self.config.param_retries:
                    default = PARAMS_READ[name]
                    if default is None:
                        return self._fail(VehicleCheckError(
                            self.vehicle_id, name, f"no PARAM_VALUE for {name} from system "
                            f"{self.sysid} after {n} requests"), now)
                    self.params[name] = default
                    self.warnings.append(f"{name} not answered; assuming PX4 default {default}")
                    continue
                self._sender.send(codec.encode_param_request_read(self.sysid, self.compid, name))
                self._param_sent[name] = (now, n + 1)
        if any(name not in self.params for name in PARAMS_READ):
            return
        hover = self.config.hover_thrust_override
        source = "hover_thrust (mission)"
        if hover is None:
            hover, source = self.params["MPC_THR_HOVER"], "MPC_THR_HOVER"
        try:
            self.hover_thrust = codec.check_hover_thrust(float(hover), source)
        except ValueError as exc:
            return self._fail(VehicleCheckError(self.vehicle_id, "MPC_THR_HOVER", str(exc)), now)
        loss_t = float(self.params["COM_OF_LOSS_T"])
        if not loss_t > 2.0 / self.config.setpoint_rate_hz:
            return self._fail(VehicleCheckError(
                self.vehicle_id, "COM_OF_LOSS_T",
                f"COM_OF_LOSS_T = {loss_t:g} s is not longer than two setpoint periods "
                f"({2.0 / self.config.setpoint_rate_hz:g} s)"), now)
        obl, rcl = int(self.params["COM_OBL_RC_ACT"]), int(self.params["NAV_RCL_ACT"])
        # PX4 without RC: Position/Altitude/Manual (0-2) fall back to NAV_RCL_ACT (observed:
        # Return with the defaults); only Land in place keeps a lost vehicle out of the others.
        if not (obl == 4 or (obl in (0, 1, 2) and rcl == 3)):
            self.warnings.append(
                f"offboard-loss action is not Land (COM_OBL_RC_ACT={obl}, NAV_RCL_ACT={rcl}): "
                "if the stream stops, PX4 may Return or hold instead of landing in place; "
                "set COM_OBL_RC_ACT=4 (docs/deployment.md)")
        if float(self.params["COM_DISARM_LAND"]) <= 0.0:
            self.warnings.append("COM_DISARM_LAND <= 0: PX4 will not auto-disarm after landing; "
                                 "the companion disarms once landed")
        # The vehicle is accepted: now configure its telemetry (nothing is changed on a vehicle
        # the companion refuses), then wait for a position.
        self._params_ok = True
        self._service_streams(now)
        if self._streams_done:
            self._set_phase(Phase.WAIT_POSITION, now)

    def _service_streams(self, now: float) -> None:
        """Telemetry set-up: one SET_MESSAGE_INTERVAL at a time, each until its COMMAND_ACK.

        Never aborts: the vehicle then just keeps its own rates.  UNSUPPORTED (no
        SET_MESSAGE_INTERVAL at all) or no ACK after the retries ends the set-up with one
        warning; FAILED for a stream being stopped means the vehicle has no such stream (PX4's
        answer for unknown ids) and is only recorded; any other refusal warns.
        """
        if self._streams_done:
            return
        cfg = self.config
        if self._streams_todo is None:
            self._streams_todo = list(cfg.stream_rates_hz) if cfg.configure_streams else []
        cmd = self._cmd
        if self._stream_cmd is not None:
            if cmd is not None and not cmd.done:
                self._service_cmd(now)          # an ACK that arrived this tick completes it now
            if cmd is None or not cmd.done:
                return
            mid, hz = self._stream_cmd
            self._stream_cmd = None
            self._cmd = None
            what = (f"{codec.message_name(mid)} ({mid}) "
                    + ("off" if hz == 0.0 else f"at {hz:g} Hz"))
            if cmd.acked_s is not None:
                self.stream_results[mid] = "accepted"
            elif cmd.rejected is not None:
                result = int(cmd.rejected[0])
                try:
                    name = MavResult(result).name
                except ValueError:
                    name = str(result)
                self.stream_results[mid] = name
                if result == MavResult.UNSUPPORTED:
                    self.warnings.append(
                        f"SET_MESSAGE_INTERVAL is UNSUPPORTED by system {self.sysid}: telemetry "
                        "stays at the vehicle's rates (more parsing load on the companion)")
                    self._streams_todo.clear()
                elif result == MavResult.FAILED and hz == 0.0:
                    self.stream_results[mid] = "no such stream"
                else:
                    self.warnings.append(f"SET_MESSAGE_INTERVAL {what} refused by system "
                                         f"{self.sysid} (MAV_RESULT_{name}); it stays at the "
                                         "vehicle's rate")
            else:
                self.stream_results[mid] = "NO_ACK"
                self.warnings.append(
                    f"SET_MESSAGE_INTERVAL {what}: no COMMAND_ACK from system {self.sysid} after "
                    f"{cmd.attempts} attempts; telemetry set-up skipped, vehicle rates kept")
                self._streams_todo.clear()
        if not self._streams_todo:
            self._streams_done = True
            return
        mid, hz = self._streams_todo.pop(0)
        self._stream_cmd = (mid, hz)
        self._start_cmd(f"set_message_interval {codec.message_name(mid)}",
                        MavCmd.SET_MESSAGE_INTERVAL,
                        lambda c, mid=mid, hz=hz: codec.encode_set_message_interval(
                            self.sysid, self.compid, mid, hz, c),
                        lambda: True, now, wait_reason=False)

    def restore_streams(self) -> int:
        """Put every stream changed in CHECKING back to the vehicle's default rate (interval 0).

        Fire and forget (the flight is over; nobody waits for the ACKs); at most once.  Returns
        the number of commands sent.
        """
        if self._streams_restored or not self.config.restore_streams_on_exit:
            return 0
        self._streams_restored = True
        n = 0
        for mid, result in self.stream_results.items():
            if result == "accepted":
                self._sender.send(codec.encode_set_message_interval(
                    self.sysid, self.compid, mid, codec.STREAM_DEFAULT))
                n += 1
        return n

    def _step_wait_position(self, now: float) -> None:
        st = self.status
        fresh = self.config.link_timeout_s
        local_ok = now - st.last_local_s <= fresh
        global_ok = now - st.last_global_s <= fresh
        if not st.home_seen and now - self._t_phase >= self.config.home_request_after_s \
                and now - self._home_requested_s >= self.config.home_request_after_s:
            self._sender.send(codec.encode_request_message(self.sysid, self.compid, 242))
            self._home_requested_s = now
        ready = (not self.config.require_ready or st.system_status == MavState.STANDBY
                 or (st.sensors_health is not None
                     and bool(st.sensors_health & MAV_SYS_STATUS_PREARM_CHECK)))
        if local_ok and global_ok and st.home_seen and ready:
            self._set_phase(Phase.STREAMING, now)
            return
        if now - self._t_phase > self.config.position_timeout_s:
            missing = [n for n, ok in (("LOCAL_POSITION_NED", local_ok),
                                       ("GLOBAL_POSITION_INT", global_ok),
                                       ("HOME_POSITION", st.home_seen),
                                       ("pre-arm checks passed (STANDBY)", ready)) if not ok]
            last = self._last_reason(-math.inf)
            hint = f" (last PX4 message: {last})" if last else ""
            self._fail(VehicleCheckError(
                self.vehicle_id, "position",
                f"after {self.config.position_timeout_s:g} s still missing "
                f"{', '.join(missing)}{hint}"), now)

    def _stream_ok(self, now: float) -> bool:
        if self._t_stream_start is None:
            return False
        return (now - self._t_stream_start >= self.config.stream_before_offboard_s
                and self.setpoints_sent - self._stream_count_at_start
                >= self.config.required_setpoints)

    def _step_streaming(self, now: float) -> None:
        if self._proceed and self._stream_ok(now):
            self._set_phase(Phase.OFFBOARD_REQUESTED, now)
            self._offboard_requested = True
            self._start_cmd("set_mode OFFBOARD", MavCmd.DO_SET_MODE,
                            lambda c: codec.encode_set_mode(self.sysid, self.compid,
                                                            MODE_OFFBOARD, c),
                            lambda: self._hb_after_ack() and self.in_offboard, now)

    def _step_offboard_requested(self, now: float) -> None:
        cmd = self._cmd
        if cmd is None:
            return
        if cmd.error is not None:
            self._fail_and_safe(cmd.error, now)
        elif cmd.done:
            self._set_phase(Phase.ARMING, now)
            if self.status.local_ned_m is not None:
                self._arm_local_z = float(self.status.local_ned_m[2])
            self._arm_sent = True
            self._start_cmd("arm", MavCmd.COMPONENT_ARM_DISARM,
                            lambda c: codec.encode_arm(self.sysid, self.compid, True, c),
                            lambda: self._hb_after_ack() and self.status.armed, now)

    def _step_arming(self, now: float) -> None:
        cmd = self._cmd
        if cmd is None:
            return
        if cmd.error is not None:
            self._fail_and_safe(cmd.error, now)
        elif cmd.done:
            self._cmd = None
            self._set_phase(Phase.FLYING, now)

    def _step_flying(self, now: float) -> None:
        st = self.status
        if not self._hb_after(self._t_phase):
            return
        if not st.armed:
            self._record(OffboardRejectedError(
                "STATE_NOT_REACHED", "flight",
                f"system {self.sysid} disarmed in flight (mode {st.mode})"
                + self._reason_suffix(self._t_phase)), now)
            self._out_of_offboard = st.mode != MODE_OFFBOARD
            self._set_phase(Phase.FAILSAFE, now)
            return
        if st.mode != MODE_OFFBOARD:
            self._out_of_offboard = True
            reason = self._last_reason(now - 3.0)
            self._record(OffboardRejectedError(
                "PX4_FAILSAFE", "offboard flight",
                f"PX4 switched system {self.sysid} out of Offboard to {st.mode}"
                + (f" ({reason})" if reason else "")), now)
            self._set_phase(Phase.FAILSAFE, now)
            if self.config.land_on_px4_failsafe and st.mode != MODE_LAND:
                self._start_land_cmd(now)

    def _step_holding(self, now: float) -> None:
        cmd = self._cmd
        if cmd is not None and cmd.error is not None:
            self._record(cmd.error, now)
            self._enter_landing(now)
        self._watch_disarm(now)

    def _step_landing(self, now: float) -> None:
        cmd = self._cmd
        if cmd is not None and cmd.error is not None:
            # NAV_LAND is always allowed by PX4; keep trying rather than give up.
            self._record(cmd.error, now)
            self._start_land_cmd(now)
        self._watch_disarm(now)

    def _step_failsafe(self, now: float) -> None:
        cmd = self._cmd
        if cmd is not None and cmd.error is not None:
            self._start_land_cmd(now)
        self._watch_disarm(now)

    def _step_safing(self, now: float) -> None:
        """Undo what was started on the ground: disarm (if an arm was sent), leave Offboard."""
        st = self.status
        cmd = self._cmd
        if cmd is not None and not cmd.done:
            return
        if cmd is not None and cmd.error is not None:
            self.warnings.append(str(cmd.error))
        self._cmd = None
        if self.airborne:
            self._enter_landing(now)
            return
        if now - self._t_phase > self.config.land_timeout_s:
            self._record(LinkTimeoutError("confirmation of disarmed and out of Offboard",
                                          self.config.land_timeout_s, system_id=self.sysid), now)
            self._set_phase(Phase.ABORTED, now)
            return
        settled = self._hb_after(max(self._safing_action_s, self._t_phase))
        if settled and not st.armed and (self._out_of_offboard or not self._offboard_requested
                                         or st.mode != MODE_OFFBOARD):
            self._out_of_offboard = True
            self._set_phase(Phase.ABORTED, now)
            return
        if (self._arm_sent and (st.armed or not self._disarm_done)) and \
                now - self._disarm_sent_s > self.config.confirm_timeout_s:
            self._disarm_sent_s = now
            self._safing_action_s = now
            self._disarm_done = True
            self._start_cmd("disarm", MavCmd.COMPONENT_ARM_DISARM,
                            lambda c: codec.encode_arm(self.sysid, self.compid, False, c),
                            lambda: self._hb_after_ack() and not self.status.armed, now)
            return
        if self._offboard_requested and not self._out_of_offboard and not st.armed and \
                now - self._hold_sent_s > self.config.confirm_timeout_s:
            self._hold_sent_s = now
            self._safing_action_s = now
            self._left_offboard_after_s = now
            self._start_cmd("set_mode HOLD", MavCmd.DO_SET_MODE,
                            lambda c: codec.encode_set_mode(self.sysid, self.compid, MODE_HOLD, c),
                            lambda: self._hb_after_ack() and self.status.mode != MODE_OFFBOARD,
                            now)
            return

    def _step_landed(self, now: float) -> None:
        pass

    def _step_aborted(self, now: float) -> None:
        pass

    # ----------------------------------------------------------------------------------------
    # transitions and helpers
    def _set_phase(self, phase: Phase, now: float) -> None:
        if phase is self.phase:
            return
        if self.spray is not None and self.phase is Phase.FLYING:
            # first of all: no spraying while PX4 (or a hold / landing) has the vehicle
            self.spray.force_off(now, f"leaving formation flight: {phase.value}")
        self.phase = phase
        self._t_phase = now
        self.history.append((now, phase))

    def _record(self, err: CompanionError, now: float) -> None:
        if self.failure is None:
            self.failure = err
        else:
            self.warnings.append(str(err))

    def _fail(self, err: CompanionError, now: float) -> None:
        """Pre-flight failure: nothing was armed, nothing to undo."""
        if self._stream_cmd is not None:        # no more telemetry set-up
            self._stream_cmd = None
            self._cmd = None
        self._record(err, now)
        self._set_phase(Phase.ABORTED, now)

    def _fail_and_safe(self, err: CompanionError, now: float) -> None:
        self._record(err, now)
        self._enter_safing(now)

    def _enter_safing(self, now: float) -> None:
        self._cmd = None
        self._set_phase(Phase.SAFING, now)
        self._left_offboard_after_s = now
        self._step_safing(now)

    def _enter_landing(self, now: float) -> None:
        self._set_phase(Phase.LANDING, now)
        self._land_started_s = now
        self._start_land_cmd(now)

    def _start_land_cmd(self, now: float) -> None:
        self._left_offboard_after_s = now
        if self._land_started_s is None:
            self._land_started_s = now
        self._start_cmd("land", MavCmd.NAV_LAND,
                        lambda c: codec.encode_land(self.sysid, self.compid, c),
                        lambda: self._hb_after_ack() and (self.status.mode == MODE_LAND
                                                          or not self.status.armed), now)

    def _watch_disarm(self, now: float) -> None:
        st = self.status
        if self._hb_after(self._t_phase) and not st.armed:
            # Disarmed: done.  PX4 may show Offboard again (it returns to the user-intended mode
            # after an auto-disarm); that is harmless while disarmed, so the stream stops.
            self._out_of_offboard = True
            self._set_phase(Phase.LANDED, now)
            return
        if st.landed_state == MavLandedState.ON_GROUND and st.armed:
            if self._on_ground_since_s is None:
                self._on_ground_since_s = now
            disarm_after = max(0.0, float(self.params.get("COM_DISARM_LAND", 2.0))) + 3.0
            if now - self._on_ground_since_s > disarm_after and \
                    now - self._disarm_sent_s > self.config.confirm_timeout_s * 2 and \
                    self.phase in (Phase.LANDING, Phase.FAILSAFE):
                self._disarm_sent_s = now
                self._sender.send(codec.encode_arm(self.sysid, self.compid, False))
        else:
            self._on_ground_since_s = None
        t0 = self._land_started_s if self._land_started_s is not None else self._t_phase
        if now - t0 > self.config.land_timeout_s:
            self._record(LinkTimeoutError("disarm after landing", self.config.land_timeout_s,
                                          system_id=self.sysid), now)
            self._set_phase(Phase.ABORTED, now)

    def _hb_after(self, t_s: float) -> bool:
        return self.status.last_heartbeat_s > t_s

    def _hb_after_ack(self) -> bool:
        cmd = self._cmd
        return cmd is not None and cmd.acked_s is not None and \
            self.status.last_heartbeat_s >= cmd.acked_s

    def _start_cmd(self, origin: str, command: MavCmd, make_spec: Callable[[int], MessageSpec],
                   confirm: Callable[[], bool], now: float, wait_reason: bool = True) -> None:
        self._cmd = _Cmd(origin, command, make_spec, confirm, now)
        self._cmd.wait_reason = wait_reason
        self._service_cmd(now)

    def _on_ack(self, msg: Any, now: float) -> None:
        cmd = self._cmd
        if cmd is None or cmd.done or msg.command != cmd.command or cmd.acked_s is not None:
            return                              # PX4 may ACK twice; late ACKs are ignored
        tgt = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        own = getattr(self._sender, "source_system", None)
        if own is not None and tgt[0] not in (0, own):
            return                              # an ACK for another client
        if msg.result == MavResult.ACCEPTED:
            cmd.acked_s = now
        elif msg.result == MavResult.IN_PROGRESS:
            cmd.sent_s = now + 2.0              # give the autopilot more time
        else:
            cmd.rejected = (int(msg.result), now)

    def _service_cmd(self, now: float) -> None:
        cmd = self._cmd
        assert cmd is not None
        cfg = self.config
        if cmd.rejected is not None:
            result, t_rej = cmd.rejected
            reason = self._last_reason(cmd.sent_s - 0.5)
            if reason is None and cmd.wait_reason and now - t_rej < cfg.reason_grace_s:
                return                          # PX4's STATUSTEXT may follow the ACK
            try:
                result_name = f"MAV_RESULT_{MavResult(result).name}"
            except ValueError:
                result_name = f"MAV_RESULT_{result}"
            cmd.error = OffboardRejectedError(result_name,
                                              f"{cmd.origin} (system {self.sysid})", reason)
            cmd.done = True
            return
        if cmd.acked_s is None:
            if now - cmd.sent_s >= cfg.ack_timeout_s:
                if cmd.attempts >= cfg.command_retries:
                    cmd.error = OffboardRejectedError(
                        "NO_ACK", f"{cmd.origin} (system {self.sysid})",
                        f"no COMMAND_ACK after {cmd.attempts} attempts "
                        f"{cfg.ack_timeout_s:g} s apart")
                    cmd.done = True
                    return
                self._sender.send(cmd.make_spec(min(cmd.attempts, 255)))
                cmd.sent_s = now
                cmd.attempts += 1
            return
        if cmd.confirm():
            cmd.done = True
        elif now - cmd.acked_s > cfg.confirm_timeout_s:
            reason = self._last_reason(cmd.sent_s - 0.5)
            cmd.error = OffboardRejectedError(
                "STATE_NOT_REACHED", f"{cmd.origin} (system {self.sysid})",
                f"accepted, but the HEARTBEAT did not confirm it within "
                f"{cfg.confirm_timeout_s:g} s (mode {self.status.mode}, "
                f"armed {self.status.armed})" + (f"; {reason}" if reason else ""))
            cmd.done = True

    def _last_reason(self, since_s: float) -> str | None:
        for text in reversed(self.status.statustexts):
            if text.t_s < since_s:
                break
            if text.severity <= MavSeverity.WARNING:
                return text.text
        return None

    def _reason_suffix(self, since_s: float) -> str:
        r = self._last_reason(since_s)
        return f" ({r})" if r else ""


def _enum_name(enum_cls: type[enum.IntEnum], value: int | None) -> str:
    if value is None:
        return "none"
    try:
        return f"{enum_cls(value).name} ({int(value)})"
    except ValueError:
        return str(value)
