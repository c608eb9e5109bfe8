"""What a vehicle lifecycle is configured with.

Its phases, the parameters and telemetry streams it sets up, and :class:`LifecycleConfig`
(timing and behaviour).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any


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
    """Return ``rates`` without the change to ATTITUDE.

    A lockstep companion's clock needs a stamped message in *every* control period, and PX4's /
    sim_bridge's 100 Hz ATTITUDE on the plant's 10 ms grid is that message (a rate set later
    would start on the grid of the command).
    """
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


