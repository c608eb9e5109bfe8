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

Parts: :mod:`~companion.offboard.lifecycle_config` (phases, configuration),
:mod:`~companion.offboard.vehicle_status` (what the vehicle reported),
:mod:`~companion.offboard.command_retry` (one command until ACK and confirmation),
:mod:`~companion.offboard.telemetry_setup`, :mod:`~companion.offboard.preflight_phases` and
:mod:`~companion.offboard.flight_phases` (the phase handlers, dispatched from
:data:`PHASE_HANDLERS`), on the shared state of :mod:`~companion.offboard.lifecycle_core`.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from companion.offboard import flight_phases, preflight_phases, telemetry_setup
from companion.offboard.lifecycle_config import (
    DEFAULT_STREAM_RATES_HZ,
    PARAMS_READ,
    PREFLIGHT_PHASES,
    TERMINAL_PHASES,
    LifecycleConfig,
    Phase,
    lockstep_stream_rates,
)
from companion.offboard.lifecycle_core import LifecycleCore
from companion.offboard.takeover import brake_setpoint
from companion.offboard.vehicle_status import VehicleStatus
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import MODE_HOLD, MODE_OFFBOARD, MavCmd, MessageSpec
from companion.transport.signing import Verdict
from flightcore import frames

__all__ = ["DEFAULT_STREAM_RATES_HZ", "PARAMS_READ", "PHASE_HANDLERS", "PREFLIGHT_PHASES",
           "TERMINAL_PHASES", "LifecycleConfig", "Phase", "VehicleLifecycle", "VehicleStatus",
           "lockstep_stream_rates"]

#: What :meth:`VehicleLifecycle.step` runs in each phase (every phase has exactly one).
PHASE_HANDLERS: dict[Phase, Callable[[LifecycleCore, float], None]] = {
    Phase.CONNECTING: preflight_phases.step_connecting,
    Phase.CHECKING: preflight_phases.step_checking,
    Phase.WAIT_POSITION: preflight_phases.step_wait_position,
    Phase.STREAMING: preflight_phases.step_streaming,
    Phase.OFFBOARD_REQUESTED: flight_phases.step_offboard_requested,
    Phase.ARMING: flight_phases.step_arming,
    Phase.FLYING: flight_phases.step_flying,
    Phase.HOLDING: flight_phases.step_holding,
    Phase.LANDING: flight_phases.step_landing,
    Phase.FAILSAFE: flight_phases.step_failsafe,
    Phase.SAFING: flight_phases.step_safing,
    Phase.LANDED: flight_phases.step_landed,
    Phase.ABORTED: flight_phases.step_aborted,
}
assert set(PHASE_HANDLERS) == set(Phase), "a phase without a handler"


class VehicleLifecycle(LifecycleCore):
    """State machine of one vehicle (see module docstring; constructor: :class:`LifecycleCore`)."""

    @property
    def terminal(self) -> bool:
        """True in LANDED / ABORTED."""
        return self.phase in TERMINAL_PHASES

    @property
    def ready(self) -> bool:
        """In STREAMING with the required stream, waiting for :meth:`proceed`."""
        return self.phase is Phase.STREAMING and self._stream_ok(self._clock.now_s())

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
            flight_phases.enter_safing(self, now)
        elif self.phase in (Phase.FLYING, Phase.HOLDING):
            if self.airborne:
                flight_phases.enter_landing(self, now)
            else:
                flight_phases.enter_safing(self, now)
        elif self.phase is Phase.FAILSAFE and not self._cmd:
            flight_phases.enter_landing(self, now)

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
        """Set the gate's boom state for this tick (acted on only while FLYING)."""
        if self.spray is not None and self.phase is Phase.FLYING:
            self.spray.want(on, self._clock.now_s())

    def link_silent(self, now_s: float) -> bool:
        """No message from this vehicle for ``link_timeout_s`` (after it was heard)."""
        return (self.status.heartbeat_count > 0
                and now_s - self.status.last_message_s > self.config.link_timeout_s)

    def on_message(self, msg: Any) -> None:
        """Feed one received message (messages of other systems are ignored)."""
        if msg.get_srcSystem() != self.sysid:
            return
        now = self._clock.now_s()
        st = self.status
        st.last_message_s = now
        mtype = msg.get_type()
        if st.apply_telemetry(mtype, msg, now):      # the streams, most messages
            return
        if mtype == "HEARTBEAT":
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

    def stream(self, thrust_n: float | None = None, euler_d_rad: Any = None) -> MessageSpec | None:
        """Send this tick's SET_ATTITUDE_TARGET if one is due; return it (or None).

        In FLYING the caller's command (collective thrust [N], desired (roll, pitch, yaw)
        [rad; body FLU in ENU]) is sent.  Otherwise (before take-off, or while PX4 is taking over)
        the lifecycle streams its own safe setpoint: zero thrust on the ground; airborne, the
        braking setpoint of :mod:`companion.offboard.takeover` (level at hover thrust when the
        velocity is stale).
        """
        if not self.wants_setpoints:
            return None
        now = self._clock.now_s()
        hover = self.hover_thrust if self.hover_thrust is not None else 0.5
        if self.phase is Phase.FLYING and thrust_n is not None and euler_d_rad is not None:
            thrust_norm = codec.normalize_thrust(thrust_n, hover, self.config.mass_kg,
                                                 self.config.gravity_m_s2)
            euler = tuple(float(a) for a in euler_d_rad)
        elif self.airborne:
            st = self.status
            v = st.local_vel_ned_m_s
            thrust_norm, euler = brake_setpoint(
                None if v is None else tuple(frames.ned_to_enu(v)), now - st.last_local_s,
                st.yaw_enu_rad, hover, self.config.gravity_m_s2)
        else:
            thrust_norm = 0.0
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

    def stream_position(self, target: codec.PositionTarget | None,
                        local_origin_enu_m: Any) -> MessageSpec | None:
        """Stream a position target in FLYING (``control.law: px4_position``), else a safe setpoint.

        In FLYING ``target`` goes out as SET_POSITION_TARGET_LOCAL_NED (PX4's own position
        controller flies it); otherwise, or while the vehicle's local->mission offset is
        unknown, :meth:`stream`'s own safe attitude setpoint (PX4 switches its offboard
        control mode with the message type).
        """
        if (self.phase is not Phase.FLYING or target is None or local_origin_enu_m is None
                or not self.wants_setpoints):
            return self.stream()
        now = self._clock.now_s()
        stamp = getattr(self._clock, "stamp_ms", None)
        t_boot_ms = stamp(now) if stamp is not None else int(now * 1000.0)
        spec = codec.encode_position_target(t_boot_ms, self.sysid, self.compid, target,
                                            local_origin_enu_m)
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
        PHASE_HANDLERS[self.phase](self, now)
        if self._cmd is not None and not self._cmd.done:
            self._service_cmd(now)
        if self.spray is not None:
            self.spray.service(now)

    def restore_streams(self) -> int:
        """Put every stream changed in CHECKING back to the vehicle's default rate (interval 0).

        Fire and forget (the flight is over; nobody waits for the ACKs); at most once.  Returns
        the number of commands sent.
        """
        return telemetry_setup.restore_streams(self)
