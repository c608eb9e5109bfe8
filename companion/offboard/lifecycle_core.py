"""The state every lifecycle part reads and writes, and the transitions they share.

Those are phase changes, recorded failures, the command in flight
(:mod:`companion.offboard.command_retry`).

:class:`~companion.offboard.lifecycle.VehicleLifecycle` adds the public interface; the phase
handlers (:mod:`~companion.offboard.preflight_phases`, :mod:`~companion.offboard.flight_phases`)
and the telemetry set-up (:mod:`~companion.offboard.telemetry_setup`) are functions of this
core, dispatched from a phase -> handler table.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from companion.errors import CompanionError
from companion.offboard.command_retry import PendingCommand
from companion.offboard.lifecycle_config import LifecycleConfig, Phase
from companion.offboard.spray_channel import SprayChannel
from companion.offboard.vehicle_status import VehicleStatus
from companion.transport import mavlink_codec as codec
from companion.transport.clock import Clock
from companion.transport.link import Sender
from companion.transport.mavlink_codec import (
    MODE_OFFBOARD,
    MavCmd,
    MavLandedState,
    MavSeverity,
    MessageSpec,
)


class LifecycleCore:
    """State of one vehicle's lifecycle (see :mod:`companion.offboard.lifecycle`).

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
        self._cmd: PendingCommand | None = None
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
        self.spray: SprayChannel | None = None
        if config.spray is not None:
            self.spray = SprayChannel(self.sysid, self.compid, config.spray, sender,
                                      config.ack_timeout_s, config.command_retries)

    @property
    def in_offboard(self) -> bool:
        """The last HEARTBEAT shows Offboard."""
        return self.status.heartbeat_count > 0 and self.status.mode == MODE_OFFBOARD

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

    def _stream_ok(self, now: float) -> bool:
        if self._t_stream_start is None:
            return False
        return (now - self._t_stream_start >= self.config.stream_before_offboard_s
                and self.setpoints_sent - self._stream_count_at_start
                >= self.config.required_setpoints)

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

    def _hb_after(self, t_s: float) -> bool:
        return self.status.last_heartbeat_s > t_s

    def _hb_after_ack(self) -> bool:
        cmd = self._cmd
        return cmd is not None and cmd.acked_s is not None and \
            self.status.last_heartbeat_s >= cmd.acked_s

    def _start_cmd(self, origin: str, command: MavCmd, make_spec: Callable[[int], MessageSpec],
                   confirm: Callable[[], bool], now: float, wait_reason: bool = True) -> None:
        self._cmd = PendingCommand(origin, command, make_spec, confirm, now)
        self._cmd.wait_reason = wait_reason
        self._service_cmd(now)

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

    def _on_ack(self, msg: Any, now: float) -> None:
        if self._cmd is not None:
            self._cmd.on_ack(msg, now, getattr(self._sender, "source_system", None))

    def _service_cmd(self, now: float) -> None:
        cmd = self._cmd
        assert cmd is not None
        cmd.service(now, self.config, self.sysid, self._sender, self._last_reason,
                    lambda: f"mode {self.status.mode}, armed {self.status.armed}",
                    self.status.heartbeat_count)
