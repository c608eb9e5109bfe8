"""MAVLink 2 codec: named enums, message specifications as data, and the pymavlink boundary.

This is the only module that calls pymavlink's encoders.  Every encoder here returns a
``MessageSpec = (name, fields)`` tuple (pymavlink message name in lower case, keyword fields),
so the content of every message the companion sends can be unit-tested without a socket;
:class:`Codec` turns a spec into bytes and bytes into pymavlink message objects.

Frames at this boundary: MAVLink's ``q`` of SET_ATTITUDE_TARGET / ATTITUDE_QUATERNION is the
rotation *from* local NED *to* body FRD in MAVLink's words, i.e. it maps FRD body vectors into
NED (named ``q_frd2ned_wxyz`` in :mod:`companion.frames`).  The companion's core works in
ENU/FLU; the conversion is done here with :mod:`companion.frames` and nowhere else.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any, Iterable, TypeAlias

import numpy as np
from pymavlink.dialects.v20 import common as _mavlink2

from companion import frames
from flightcore.px4_modes import (  # noqa: F401
    MODE_HOLD,
    MODE_LAND,
    MODE_OFFBOARD,
    MODE_RTL,
    Px4AutoSubMode,
    Px4MainMode,
    Px4Mode,
)

MessageSpec: TypeAlias = tuple[str, dict[str, Any]]
"""(pymavlink message name in lower case, keyword fields) -- a message as data."""

STATUSTEXT_CHUNK_LEN = 50  # characters in one STATUSTEXT.text


# --- enums (values from mavlink common.xml / minimal.xml and PX4 px4_custom_mode.h) ----------

class AttitudeTargetMask(IntFlag):
    """ATTITUDE_TARGET_TYPEMASK: bits say which SET_ATTITUDE_TARGET fields to *ignore*."""

    BODY_ROLL_RATE_IGNORE = 1
    BODY_PITCH_RATE_IGNORE = 2
    BODY_YAW_RATE_IGNORE = 4
    THRUST_BODY_SET = 32
    THROTTLE_IGNORE = 64
    ATTITUDE_IGNORE = 128
    #: attitude + collective thrust, body rates ignored (0x07, what MAVSDK sends; PX4 then
    #: runs its attitude controller only, its rate controller following it).
    ATTITUDE_AND_THRUST = BODY_ROLL_RATE_IGNORE | BODY_PITCH_RATE_IGNORE | BODY_YAW_RATE_IGNORE


#: SET_POSITION_TARGET_LOCAL_NED type_mask: position + velocity + acceleration + yaw used,
#: only the yaw rate ignored (POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
POSITION_TARGET_PVA_YAW = 2048
MAV_FRAME_LOCAL_NED = 1


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """A position setpoint for PX4's own position controller, in the mission's frames.

    pos_enu_m [m; mission ENU], vel_enu_m_s [m/s] and acc_enu_m_s2 [m/s^2] (feed-forwards),
    yaw_enu_rad [rad; from East, counter-clockwise].  Sent as SET_POSITION_TARGET_LOCAL_NED
    by :func:`encode_position_target`.
    """

    pos_enu_m: tuple[float, float, float]
    vel_enu_m_s: tuple[float, float, float]
    acc_enu_m_s2: tuple[float, float, float]
    yaw_enu_rad: float


class MavCmd(IntEnum):
    """MAV_CMD values used by the companion."""

    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_SET_SERVO = 183
    DO_SET_ACTUATOR = 187
    COMPONENT_ARM_DISARM = 400
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512


class MavResult(IntEnum):
    """MAV_RESULT of COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class MavModeFlag(IntFlag):
    """MAV_MODE_FLAG bits of HEARTBEAT.base_mode."""

    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


class MavType(IntEnum):
    """MAV_TYPE values the companion sends or checks."""

    GENERIC = 0
    FIXED_WING = 1
    QUADROTOR = 2
    HEXAROTOR = 13
    GCS = 6
    ONBOARD_CONTROLLER = 18


class MavAutopilot(IntEnum):
    """MAV_AUTOPILOT values."""

    GENERIC = 0
    ARDUPILOTMEGA = 3
    INVALID = 8
    PX4 = 12


class MavComponent(IntEnum):
    """MAV_COMPONENT ids."""

    AUTOPILOT1 = 1
    ONBOARD_COMPUTER = 191


class MavState(IntEnum):
    """MAV_STATE of HEARTBEAT.system_status."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7
    FLIGHT_TERMINATION = 8


class MavLandedState(IntEnum):
    """MAV_LANDED_STATE of EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MavParamType(IntEnum):
    """MAV_PARAM_TYPE (PX4 uses INT32 and REAL32)."""

    UINT8 = 1
    INT8 = 2
    UINT16 = 3
    INT16 = 4
    UINT32 = 5
    INT32 = 6
    REAL32 = 9


class MavSeverity(IntEnum):
    """MAV_SEVERITY of STATUSTEXT (lower is more severe)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


# PX4 flight modes: one table shared with the plant (flightcore.px4_modes).


# --- thrust normalisation ----------------------------------------------------------------------

def check_hover_thrust(hover_thrust: float, source: str = "MPC_THR_HOVER") -> float:
    """Return ``hover_thrust`` if it lies strictly inside (0, 1); raise ``ValueError`` otherwise."""
    h = float(hover_thrust)
    if not (math.isfinite(h) and 0.0 < h < 1.0):
        raise ValueError(
            f"{source} = {hover_thrust!r} is outside (0, 1): normalized hover thrust must be a "
            "fraction of full thrust; check the vehicle's MPC_THR_HOVER parameter")
    return h


def normalize_thrust(thrust_n: float, hover_thrust: float, mass_kg: float,
                     gravity_m_s2: float) -> float:
    """Map collective thrust [N] to PX4 normalized thrust, ``F * hover / (m g)`` in [0, 1].

    PX4's own position controller uses this linear model (normalized thrust proportional to
    specific force, ``hover`` <-> 1 g; PositionControl.cpp ``_accelerationControl``).
    A non-finite force maps to 0 (motors idle) rather than to a NaN on the wire.
    """
    h = check_hover_thrust(hover_thrust)
    if not (mass_kg > 0.0 and gravity_m_s2 > 0.0):
        raise ValueError(f"mass_kg ({mass_kg}) and gravity_m_s2 ({gravity_m_s2}) must be > 0")
    f = float(thrust_n)
    if not math.isfinite(f):
        return 0.0
    return min(1.0, max(0.0, f * h / (mass_kg * gravity_m_s2)))


# --- encoders (all return MessageSpec) -------------------------------------------------------

def encode_attitude_target(t_boot_ms: int, target_system: int, target_component: int,
                           thrust_norm: float, *, euler_enu_flu_rad: Iterable[float] | None = None,
                           q_flu2enu_wxyz: np.ndarray | None = None) -> MessageSpec:
    """SET_ATTITUDE_TARGET (attitude + collective thrust, type_mask 0x07).

    Parameters
    ----------
    t_boot_ms : companion time since boot [ms] (PX4 ignores it; kept monotonic for logs).
    target_system, target_component : the vehicle's ids.
    thrust_norm : normalized collective thrust, must already be in [0, 1]
        (see :func:`normalize_thrust`).
    euler_enu_flu_rad : desired (roll, pitch, yaw) [rad; body FLU in ENU, Z-Y-X, yaw from East
        counter-clockwise, positive pitch nose-down] -- or --
    q_flu2enu_wxyz : desired attitude quaternion [body FLU -> ENU; w x y z].
    """
    if (euler_enu_flu_rad is None) == (q_flu2enu_wxyz is None):
        raise ValueError("give exactly one of euler_enu_flu_rad and q_flu2enu_wxyz")
    if q_flu2enu_wxyz is None:
        roll, pitch, yaw = (float(a) for a in euler_enu_flu_rad)  # type: ignore[union-attr]
        if not all(math.isfinite(a) for a in (roll, pitch, yaw)):
            raise ValueError(f"non-finite desired attitude {(roll, pitch, yaw)}")
        q_flu2enu_wxyz = frames.euler_zyx_to_quat(roll, pitch, yaw)
    q_frd2ned = frames.q_flu2enu_to_q_frd2ned(np.asarray(q_flu2enu_wxyz, dtype=float))
    thrust = float(thrust_norm)
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise ValueError(f"thrust_norm {thrust_norm!r} outside [0, 1]")
    return ("set_attitude_target", dict(
        time_boot_ms=int(t_boot_ms) & 0xFFFFFFFF,
        target_system=int(target_system), target_component=int(target_component),
        type_mask=int(AttitudeTargetMask.ATTITUDE_AND_THRUST),
        q=[float(c) for c in q_frd2ned],
        body_roll_rate=0.0, body_pitch_rate=0.0, body_yaw_rate=0.0,
        thrust=thrust))


def encode_position_target(t_boot_ms: int, target_system: int, target_component: int,
                           target: PositionTarget, local_origin_enu_m: Iterable[float]
                           ) -> MessageSpec:
    """Encode a position target as SET_POSITION_TARGET_LOCAL_NED in the vehicle's local NED.

    MAV_FRAME_LOCAL_NED, type_mask 2048: position, velocity and acceleration feed-forward and
    yaw; PX4 runs its mc_pos_control on them.

    ``local_origin_enu_m``: where the vehicle's local NED origin lies in mission ENU (the
    state estimator's offset): local NED = ENU->NED of (mission ENU - origin).
    """
    origin = np.asarray(list(local_origin_enu_m), dtype=float)
    vals = [*target.pos_enu_m, *target.vel_enu_m_s, *target.acc_enu_m_s2, target.yaw_enu_rad]
    if not all(math.isfinite(float(v)) for v in vals) or not np.all(np.isfinite(origin)):
        raise ValueError(f"non-finite position target {target} (origin {origin.tolist()})")
    p = frames.enu_to_ned(np.asarray(target.pos_enu_m, dtype=float) - origin)
    v = frames.enu_to_ned(target.vel_enu_m_s)
    a = frames.enu_to_ned(target.acc_enu_m_s2)
    yaw_ned = frames.euler_enu_to_ned(0.0, 0.0, float(target.yaw_enu_rad))[2]
    return ("set_position_target_local_ned", dict(
        time_boot_ms=int(t_boot_ms) & 0xFFFFFFFF,
        target_system=int(target_system), target_component=int(target_component),
        coordinate_frame=MAV_FRAME_LOCAL_NED, type_mask=POSITION_TARGET_PVA_YAW,
        x=float(p[0]), y=float(p[1]), z=float(p[2]),
        vx=float(v[0]), vy=float(v[1]), vz=float(v[2]),
        afx=float(a[0]), afy=float(a[1]), afz=float(a[2]), yaw=float(yaw_ned), yaw_rate=0.0))


def encode_heartbeat_companion() -> MessageSpec:
    """Encode the companion's own HEARTBEAT: onboard controller, no autopilot, active."""
    return ("heartbeat", dict(
        type=int(MavType.ONBOARD_CONTROLLER), autopilot=int(MavAutopilot.INVALID),
        base_mode=0, custom_mode=0, system_status=int(MavState.ACTIVE), mavlink_version=3))


def encode_command_long(target_system: int, target_component: int, command: MavCmd,
                        params: Iterable[float] = (), confirmation: int = 0) -> MessageSpec:
    """COMMAND_LONG; missing params are sent as NaN (PX4's "unset", as MAVSDK does)."""
    p = [float(x) for x in params]
    if len(p) > 7:
        raise ValueError(f"COMMAND_LONG has 7 params, got {len(p)}")
    p += [math.nan] * (7 - len(p))
    return ("command_long", dict(
        target_system=int(target_system), target_component=int(target_component),
        command=int(command), confirmation=int(confirmation) & 0xFF,
        param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4], param6=p[5],
        param7=p[6]))


def encode_set_mode(target_system: int, target_component: int, mode: Px4Mode,
                    confirmation: int = 0) -> MessageSpec:
    """DO_SET_MODE (176): param1 base mode CUSTOM_MODE_ENABLED, param2 main, param3 sub mode."""
    return encode_command_long(target_system, target_component, MavCmd.DO_SET_MODE,
                               (float(MavModeFlag.CUSTOM_MODE_ENABLED), float(mode.main),
                                float(mode.sub)), confirmation)


def encode_arm(target_system: int, target_component: int, arm: bool,
               confirmation: int = 0) -> MessageSpec:
    """COMPONENT_ARM_DISARM (400): param1 1 arm / 0 disarm, param2 0 (never forced)."""
    return encode_command_long(target_system, target_component, MavCmd.COMPONENT_ARM_DISARM,
                               (1.0 if arm else 0.0, 0.0), confirmation)


def encode_land(target_system: int, target_component: int, confirmation: int = 0) -> MessageSpec:
    """NAV_LAND (21) at the current position (all params NaN)."""
    return encode_command_long(target_system, target_component, MavCmd.NAV_LAND, (),
                               confirmation)


def encode_set_actuator(target_system: int, target_component: int, actuator: int,
                        value: float, actuator_set: int = 0,
                        confirmation: int = 0) -> MessageSpec:
    """Encode DO_SET_ACTUATOR (187): param ``actuator`` (1..6) = ``value`` in [-1, 1].

    The other five are NaN (PX4: leave those outputs unchanged), param7 the index of the set of
    six (PX4 maps param N to the output whose function is "Peripheral via Actuator Set N").
    """
    if not 1 <= actuator <= 6:
        raise ValueError(f"actuator must be 1..6, got {actuator}")
    p = [math.nan] * 6
    p[actuator - 1] = float(value)
    return encode_command_long(target_system, target_component, MavCmd.DO_SET_ACTUATOR,
                               p + [float(actuator_set)], confirmation)


def encode_set_servo(target_system: int, target_component: int, instance: int, pwm_us: float,
                     confirmation: int = 0) -> MessageSpec:
    """DO_SET_SERVO (183): servo ``instance`` to ``pwm_us`` (params 3-7 zero)."""
    return encode_command_long(target_system, target_component, MavCmd.DO_SET_SERVO,
                               (float(instance), float(pwm_us), 0, 0, 0, 0, 0), confirmation)


def encode_request_message(target_system: int, target_component: int, message_id: int,
                           confirmation: int = 0) -> MessageSpec:
    """REQUEST_MESSAGE (512) for one message id (params 2-7 zero)."""
    return encode_command_long(target_system, target_component, MavCmd.REQUEST_MESSAGE,
                               (float(message_id), 0, 0, 0, 0, 0, 0), confirmation)


def encode_setup_signing(target_system: int, target_component: int, secret_key: bytes,
                         initial_timestamp: int) -> MessageSpec:
    """SETUP_SIGNING (256): the 32-byte key and the timestamp [10 us since 2015] to start at.

    The key crosses the link in clear: send it only over a link nobody else can hear (PX4
    accepts it on USB only); the link never writes it to the .tlog.
    """
    key = bytes(secret_key)
    if len(key) != 32:
        raise ValueError("SETUP_SIGNING needs a 32-byte key")
    return ("setup_signing", dict(target_system=int(target_system),
                                  target_component=int(target_component),
                                  secret_key=list(key), initial_timestamp=int(initial_timestamp)))


#: ``rate_hz`` of :func:`encode_set_message_interval` that stops a stream (interval -1).
STREAM_OFF = 0.0
#: ``rate_hz`` of :func:`encode_set_message_interval` that restores the default (interval 0).
STREAM_DEFAULT = None


def message_interval_us(rate_hz: float | None) -> float:
    """Return SET_MESSAGE_INTERVAL's param2 for ``rate_hz``.

    -1 stops (``rate_hz`` 0), 0 is the default rate (None), otherwise the period [us] of
    ``rate_hz``.
    """
    if rate_hz is None:
        return 0.0
    r = float(rate_hz)
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"stream rate {rate_hz!r} must be >= 0 Hz (0 stops the stream)")
    return -1.0 if r == 0.0 else round(1e6 / r)


def encode_set_message_interval(target_system: int, target_component: int, message_id: int,
                                rate_hz: float | None, confirmation: int = 0) -> MessageSpec:
    """Encode SET_MESSAGE_INTERVAL (511): p1 message id, p2 interval [us].

    p2 comes from :func:`message_interval_us`; p3-p7 are zero (PX4 answers FAILED to a non-zero
    p3/p4/p7, and NaN is not zero there).
    """
    return encode_command_long(target_system, target_component, MavCmd.SET_MESSAGE_INTERVAL,
                               (float(message_id), message_interval_us(rate_hz), 0, 0, 0, 0, 0),
                               confirmation)


def message_name(message_id: int) -> str:
    """MAVLink name of a common-dialect message id (``"ATTITUDE"``), or ``"MSG_<id>"``."""
    cls = _mavlink2.mavlink_map.get(int(message_id))
    return cls.msgname if cls is not None else f"MSG_{int(message_id)}"


def encode_param_request_read(target_system: int, target_component: int,
                              param_id: str) -> MessageSpec:
    """PARAM_REQUEST_READ by name (param_index -1)."""
    if not 0 < len(param_id) <= 16:
        raise ValueError(f"parameter name {param_id!r} must be 1-16 characters")
    return ("param_request_read", dict(
        target_system=int(target_system), target_component=int(target_component),
        param_id=param_id.encode("ascii"), param_index=-1))


# --- decoders ---------------------------------------------------------------------------------

def decode_param_value(param_value: float, param_type: int) -> float | int:
    """Value of a PARAM_VALUE, with PX4's byte-wise encoding of integer types.

    PX4 (PARAM_ENCODE_BYTEWISE) puts the integer's bytes into the float field: 10040 arrives
    as about 1.4e-41, which a plain float read would show as 0.
    """
    t = int(param_type)
    if t == MavParamType.REAL32:
        return float(param_value)
    raw = struct.pack("<f", float(param_value))
    formats: dict[int, str] = {MavParamType.UINT8: "<B3x", MavParamType.INT8: "<b3x",
           MavParamType.UINT16: "<H2x", MavParamType.INT16: "<h2x",
           MavParamType.UINT32: "<I", MavParamType.INT32: "<i"}
    fmt = formats.get(t)
    if fmt is None:
        raise ValueError(f"unsupported MAV_PARAM_TYPE {param_type}")
    return struct.unpack(fmt, raw)[0]


def encode_param_value_bytewise(value: int, param_type: MavParamType) -> float:
    """Inverse of :func:`decode_param_value` for integer types (used by test peers)."""
    fmt = {MavParamType.INT32: "<i", MavParamType.UINT32: "<I"}[param_type]
    return struct.unpack("<f", struct.pack(fmt, int(value)))[0]


def param_name(raw: str | bytes) -> str:
    """PARAM_VALUE.param_id as a clean string (pymavlink may give str or bytes)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


@dataclass(frozen=True, slots=True)
class StatusText:
    """A complete (reassembled) STATUSTEXT."""

    t_s: float
    sysid: int
    compid: int
    severity: int
    text: str


class StatusTextAssembler:
    """Reassembles chunked STATUSTEXT (MAVLink 2 ``id`` / ``chunk_seq``).

    A message with id 0 is complete.  With id != 0 the chunks are joined in chunk_seq order; the
    text is complete at the first chunk shorter than 50 characters (or containing NUL).  Partial
    texts older than ``stale_s`` are flushed as they are.  PX4 ends texts with a tab, which is
    stripped.
    """

    def __init__(self, stale_s: float = 2.0) -> None:
        self._stale_s = stale_s
        self._parts: dict[tuple[int, int, int], tuple[float, int, dict[int, str]]] = {}

    def feed(self, t_s: float, sysid: int, compid: int, severity: int, text: str | bytes,
             msg_id: int = 0, chunk_seq: int = 0) -> list[StatusText]:
        """Add one STATUSTEXT; return the texts completed by it (and any stale ones)."""
        if isinstance(text, bytes):
            text = text.decode("utf-8", errors="replace")
        done: list[StatusText] = []
        for key, (t0, sev, parts) in list(self._parts.items()):
            if t_s - t0 > self._stale_s:
                del self._parts[key]
                done.append(self._join(t0, key, sev, parts))
        final = "\x00" in text or len(text) < STATUSTEXT_CHUNK_LEN
        text = text.split("\x00", 1)[0]
        if msg_id == 0:
            done.append(StatusText(t_s, sysid, compid, int(severity), text.rstrip("\t\r\n ")))
            return done
        key = (sysid, compid, int(msg_id))
        t0, sev, parts = self._parts.get(key, (t_s, int(severity), {}))
        parts[int(chunk_seq)] = text
        if final:
            self._parts.pop(key, None)
            done.append(self._join(t0, key, sev, parts))
        else:
            self._parts[key] = (t0, sev, parts)
        return done

    @staticmethod
    def _join(t0: float, key: tuple[int, int, int], sev: int, parts: dict[int, str]) -> StatusText:
        text = "".join(parts[i] for i in sorted(parts))
        return StatusText(t0, key[0], key[1], sev, text.rstrip("\t\r\n "))


# --- the pymavlink boundary -------------------------------------------------------------------

class Codec:
    """Encodes :data:`MessageSpec` s to MAVLink 2 bytes and parses bytes into messages.

    One instance per connection (pymavlink keeps the sequence number and the parser state).
    No I/O: bytes in, bytes out.  With a ``signer``
    (:class:`companion.transport.signing.OutgoingSigner`) every frame is MAVLink 2 signed.
    Parsing never checks signatures (the link judges them with its own verifier).
    """

    def __init__(self, source_system: int, source_component: int, signer: Any = None) -> None:
        self._mav = _mavlink2.MAVLink(None, srcSystem=int(source_system),
                                      srcComponent=int(source_component))
        self._mav.robust_parsing = True
        self._parser = _mavlink2.MAVLink(None)     # never keyed: signed frames parse as such
        self._parser.robust_parsing = True
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        self.signer = signer

    def encode(self, spec: MessageSpec) -> bytes:
        """Pack a spec into one MAVLink 2 frame (signed if the codec has a signer)."""
        name, fields = spec
        try:
            encoder = getattr(self._mav, f"{name}_encode")
        except AttributeError:
            raise ValueError(f"unknown MAVLink message {name!r}") from None
        msg = encoder(**fields)
        if self.signer is not None:
            self.signer.prepare(self._mav)
        return bytes(msg.pack(self._mav))

    def parse(self, data: bytes) -> list[Any]:
        """Parse bytes (any framing boundary) into messages; corrupt frames are dropped."""
        out = []
        try:
            msgs = self._parser.parse_buffer(data) or []
        except _mavlink2.MAVError:
            msgs = []
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                out.append(m)
        return out


def spec_message_id(spec: MessageSpec) -> int:
    """MAVLink message id of a spec (e.g. 82 for set_attitude_target)."""
    return int(getattr(_mavlink2, f"MAVLINK_MSG_ID_{spec[0].upper()}"))


def message_from_bytes(data: bytes) -> list[Any]:
    """Parse frames with a throw-away parser (tests, tlog tools)."""
    return Codec(0, 0).parse(data)
