"""Multi-vehicle flight driver: runs every vehicle's lifecycle, streams setpoints, keeps it safe.

:func:`fly` is the loop behind ``companion fly``.  Per tick (``setpoint_rate_hz`` on the injected
clock): read every link, feed lifecycles and state estimators, step the lifecycles, call the
formation controller for the flying vehicles, check the safety limits, send one
SET_ATTITUDE_TARGET per vehicle that needs one (SET_POSITION_TARGET_LOCAL_NED in FLYING with
``control.law: px4_position``), and the companion HEARTBEAT at 1 Hz per link.

Fleet rules (``docs/notes/offboard.md``):

* nobody is asked to enter Offboard until *every* vehicle passed its checks and streamed for
  the required time (so a missing vehicle or a bad parameter leaves nothing armed);
* the mission clock (``t_s`` of ``controller_step``) starts when all vehicles are armed;
* Ctrl-C / SIGTERM: every airborne vehicle is switched to Land at once, vehicles on the ground
  are disarmed, the stream runs until each vehicle is seen out of Offboard, and the loop waits
  for touchdown and disarm;
* a vehicle whose link goes silent, that PX4 takes out of Offboard (failsafe), or that breaks a
  safety limit is landed; the others are held in place (PX4 Hold) for ``hold_before_land_s``
  and then landed -- or landed at once, with ``LinkLossAction.LAND``.
"""

from __future__ import annotations

import enum
import signal
import sys
import threading
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from companion.errors import CompanionError, LinkTimeoutError, OffboardRejectedError
from companion.offboard.lifecycle import LifecycleConfig, Phase, VehicleLifecycle
from companion.offboard.safety import SafetyLimits, check_safety
from companion.offboard.state_estimate import StateEstimator, VehicleStateEstimate
from companion.transport.clock import Clock
from companion.transport.link import LinkOpenError, MavLink, wait_any_readable
from companion.transport.mavlink_codec import PositionTarget

# the safety limits live in companion.offboard.safety; re-exported as part of the driver's API
__all__ = ["ExitStatus", "FlightResult", "LinkLossAction", "RunnerConfig",
           "SafetyLimits", "VehicleEndpoint", "check_safety", "fly"]

ControllerStep = Callable[[float, Mapping[str, VehicleStateEstimate]],
                          Mapping[str, tuple[Any, ...]]]
"""``controller_step(t_s, states) -> {vehicle_id: (thrust_n, euler_d_rad (3,)[, spray_on])}``.

``t_s`` is mission time [s] (0 when all vehicles are armed); ``states`` holds every vehicle with
an estimate; commands are collective thrust [N] and desired (roll, pitch, yaw) [rad; body FLU in
ENU], optionally the spray boom state (sent by the lifecycle as the mission's spray command on
a change).  Or, for PX4's own position control (``control.law: px4_position``),
``(PositionTarget[, spray_on])``: sent as SET_POSITION_TARGET_LOCAL_NED in the vehicle's local
NED frame.  Vehicles missing from the returned mapping get a level hover setpoint."""


class ExitStatus(enum.Enum):
    """How a flight ended; ``exit_code`` is the process exit status of ``companion fly``."""

    COMPLETED = 0
    INTERRUPTED = 10
    PREFLIGHT_FAILED = 11
    REJECTED = 12
    LINK_LOST = 13
    PX4_FAILSAFE = 14
    SAFETY_LANDED = 15
    LAND_TIMEOUT = 16
    INTERNAL_ERROR = 17

    @property
    def exit_code(self) -> int:
        """Process exit status."""
        return int(self.value)


class LinkLossAction(enum.Enum):
    """What the other vehicles do when one is lost (link silent, failsafe, safety landing)."""

    HOLD = "hold"
    LAND = "land"


@dataclass(frozen=True, slots=True)
class VehicleEndpoint:
    """One vehicle: mission id, MAVLink ids, and the link it is on (links may be shared)."""

    vehicle_id: str
    sysid: int
    link: MavLink
    compid: int = 1


@dataclass(frozen=True, slots=True)
class RunnerConfig:
    """Fleet-level settings."""

    lifecycle: LifecycleConfig
    safety: SafetyLimits = SafetyLimits()
    link_loss_action: LinkLossAction = LinkLossAction.HOLD
    hold_before_land_s: float = 10.0
    mission_duration_s: float | None = None
    preflight_timeout_s: float = 60.0
    # A tick that starts late runs at once, and so do the periods missed, as long as the loop is
    # at most this many periods behind; further behind, the missed periods are dropped and the
    # grid restarts.  A short stall (the OS preempting the companion for a few ms: several
    # periods at sim_bridge --speed 10) then costs no setpoints in vehicle time; PX4 uses the
    # newest setpoint, so the catch-up burst is harmless, and its length is bounded.  1: drop
    # every tick more than one period late.
    max_catch_up_periods: int = 10
    # Mission time never advances more than this many periods in one tick.  A later tick (the
    # companion was starved or stalled) advances it one period; a tick while the vehicles'
    # time stands still (the clock ran past their newest telemetry by more than this) does not
    # advance it at all and re-sends the last setpoints.  Either way the reference and the
    # controller resume where they were instead of flying through the gap.
    max_mission_step_periods: int = 5
    # ... and the vehicles' time stands still when no newer vehicle time arrived for this many
    # periods (telemetry comes at 50 Hz, a busy plant adds tens of ms of jitter).
    max_stale_periods: int = 10
    # A vehicle whose LOCAL_POSITION_NED is older than this [s] is flying blind: the controller
    # computes from a state that is no longer true (and its integrators wind up on that error:
    # in the fault table a vehicle whose telemetry went silent for 2 s climbed 2.6 m and flew
    # 2.6 m sideways on such setpoints), so its attitude setpoints are replaced by the
    # lifecycle's safe one (level at hover thrust: its velocity is stale too) until telemetry
    # returns.  7.5 periods of the 50 Hz stream; raise it for a slower stream.
    blind_after_s: float = 0.15

    @property
    def setpoint_rate_hz(self) -> float:
        """Stream and tick rate [Hz] (from the lifecycle config)."""
        return self.lifecycle.setpoint_rate_hz


@dataclass(frozen=True, slots=True)
class VehicleOutcome:
    """How one vehicle's flight ended."""

    vehicle_id: str
    sysid: int
    phase: Phase
    failure: str | None
    end_reason: str | None
    setpoints_sent: int
    warnings: tuple[str, ...]
    history: tuple[tuple[float, str], ...]
    spray: Mapping[str, Any] | None = None      # SprayChannel.summary() when spraying


@dataclass(frozen=True, slots=True)
class MissionHold:
    """A stretch of ticks in which mission time was held (see ``max_mission_step_periods``)."""

    mission_t_s: float          # mission time at which it was held
    held_s: float               # clock time not flown through
    ticks: int
    reason: str


@dataclass(frozen=True, slots=True)
class FlightResult:
    """Result of :func:`fly`; ``message`` describes the check that set ``status``."""

    status: ExitStatus
    message: str
    vehicles: Mapping[str, VehicleOutcome]
    mission_time_s: float
    armed_any: bool
    error: CompanionError | None = None
    holds: tuple[MissionHold, ...] = ()

    @property
    def exit_code(self) -> int:
        """Process exit status for this result."""
        return self.status.exit_code


@dataclass(frozen=True, slots=True)
class TickInfo:
    """What :func:`fly` passes to ``on_tick`` every tick (for logs and live progress)."""

    t_s: float                                  # companion clock
    mission_t_s: float | None                   # None before all vehicles are armed
    phases: Mapping[str, Phase]
    states: Mapping[str, VehicleStateEstimate]
    commands: Mapping[str, tuple[Any, ...]]
    hold: str | None = None                     # why mission time was held this tick


# --- the loop -----------------------------------------------------------------------------------

class _StopFlag:
    """Set by SIGINT / SIGTERM (or by the caller's event)."""

    def __init__(self, event: threading.Event | None) -> None:
        self.event = event
        self.signal_name: str | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        self.signal_name = signal.Signals(signum).name

    @property
    def is_set(self) -> bool:
        return self.signal_name is not None or (self.event is not None and self.event.is_set())


def fly(endpoints: Sequence[VehicleEndpoint], controller_step: ControllerStep,
        estimators: Mapping[str, StateEstimator], config: RunnerConfig, clock: Clock, *,
        is_complete: Callable[[float, Mapping[str, VehicleStateEstimate]], bool] | None = None,
        on_tick: Callable[[TickInfo], None] | None = None,
        stop_event: threading.Event | None = None,
        handle_signals: bool = True,
        start_gate: Callable[[], bool] | None = None,
        land_request: Callable[[], str | None] | None = None) -> FlightResult:
    """Fly the fleet; return how it ended (never raises for flight outcomes).

    Parameters
    ----------
    endpoints : one per vehicle, mission order; links are connected here (if not already) and
        closed at the end.
    controller_step : see :data:`ControllerStep`.
    estimators : ``{vehicle_id: StateEstimator}`` (frame set-up per vehicle).
    config : :class:`RunnerConfig`.
    clock : a :class:`~companion.transport.clock.Clock`; a ``VehicleClock`` is fed with the
        vehicles' ``time_boot_ms`` and TIMESYNC here.
    is_complete : optional ``(mission_t_s, states) -> bool``; True lands everyone (COMPLETED).
    on_tick : optional callback with a :class:`TickInfo` per tick.
    stop_event : optional event with the same effect as Ctrl-C.
    handle_signals : install SIGINT/SIGTERM handlers (only possible in the main thread).
    start_gate : optional ``() -> bool``; the Offboard request waits until it is True too (one
        companion per drone: its neighbours' companions reported ready).
    land_request : optional ``() -> reason | None``, asked every tick in flight; a reason lands
        every vehicle of this runner (LINK_LOST: a neighbour fault or a peer's "land all").
    """
    return _Flight(endpoints, controller_step, estimators, config, clock, is_complete, on_tick,
                   stop_event, handle_signals, start_gate, land_request).run()


class _Flight:
    def __init__(self, endpoints: Sequence[VehicleEndpoint], controller_step: ControllerStep,
                 estimators: Mapping[str, StateEstimator], config: RunnerConfig, clock: Clock,
                 is_complete: Any, on_tick: Any, stop_event: threading.Event | None,
                 handle_signals: bool, start_gate: Callable[[], bool] | None = None,
                 land_request: Callable[[], str | None] | None = None) -> None:
        ids = [e.vehicle_id for e in endpoints]
        if len(set(ids)) != len(ids):
            raise ValueError(f"duplicate vehicle ids in {ids}")
        keys = [(id(e.link), e.sysid) for e in endpoints]
        if len(set(keys)) != len(keys):
            raise ValueError("two vehicles share a link and a system id")
        missing = [i for i in ids if i not in estimators]
        if missing:
            raise ValueError(f"no StateEstimator for {missing}")
        self.endpoints = list(endpoints)
        self.controller_step = controller_step
        self.estimators = estimators
        self.config = config
        self.clock = clock
        self.is_complete = is_complete
        self.on_tick = on_tick
        self.stop = _StopFlag(stop_event)
        self.handle_signals = handle_signals
        self.start_gate = start_gate
        self.land_request = land_request
        self.links: list[MavLink] = []
        for e in endpoints:
            if all(e.link is not lk for lk in self.links):
                self.links.append(e.link)
        self.lcs: dict[str, VehicleLifecycle] = {}
        self.cause: tuple[ExitStatus, str, CompanionError | None] | None = None
        self.mission_t0: float | None = None
        self.lost: set[str] = set()
        self.hold_started_s: float | None = None
        self.violation_since: dict[str, float] = {}
        self.interrupted = False
        self.armed_any = False
        self.t_end_mission = 0.0
        self.mission_t = 0.0
        self._prev_now: float | None = None
        self._last_commands: Mapping[str, tuple[Any, ...]] = {}
        self._blind_since: dict[str, float] = {}
        self._blind_episodes: dict[str, list[float]] = {}
        self.holds: list[MissionHold] = []
        self._holding = False
        self._hold_stale = False

    def _set_cause(self, status: ExitStatus, message: str,
                   error: CompanionError | None = None) -> None:
        if self.cause is None:
            self.cause = (status, message, error)

    def run(self) -> FlightResult:
        old_handlers: dict[signal.Signals, Any] = {}
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old_handlers[sig] = signal.signal(sig, self.stop)
        opened: list[MavLink] = []
        # Another busy thread in this process holds the interpreter for up to the switch
        # interval (5 ms by default) each time the loop gives it up (every socket call and
        # sleep): a tick could take tens of ms.  1 ms keeps the loop's share.
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, 0.001))
        try:
            for lk in self.links:
                if not lk.is_open:
                    try:
                        lk.connect()
                    except LinkOpenError as exc:
                        return self._result_before_start(exc)
                    opened.append(lk)
            for e in self.endpoints:
                self.lcs[e.vehicle_id] = VehicleLifecycle(e.vehicle_id, e.sysid, e.compid, e.link,
                                                          self.clock, self.config.lifecycle)
            self._loop()
            self._restore_streams()
        finally:
            sys.setswitchinterval(switch)
            for lk in opened:
                lk.close()
            for sig, h in old_handlers.items():
                signal.signal(sig, h)
        return self._result()

    def _restore_streams(self) -> None:
        """Leave each vehicle's telemetry at its default rates again (polite, best effort)."""
        for lc in self.lcs.values():
            try:
                lc.restore_streams()
            except (OSError, CompanionError):
                pass

    def _result_before_start(self, exc: CompanionError) -> FlightResult:
        return FlightResult(ExitStatus.PREFLIGHT_FAILED, f"pre-flight failed: {exc}", {}, 0.0,
                            False, exc)

    # ------------------------------------------------------------------------------------------
    def _receive(self, now: float) -> None:
        """Dispatch every message that arrived to its lifecycle, estimator and the clock."""
        by_sysid, est_by_key = self._by_key
        observe = getattr(self.clock, "observe_boot_ms", None)
        observe_s = getattr(self.clock, "observe_boot_s", None)
        for lk in self.links:
            for msg in lk.poll():
                key = (id(lk), msg.get_srcSystem())
                lc = by_sysid.get(key)
                if lc is None:
                    continue
                if observe is not None:
                    tb = getattr(msg, "time_boot_ms", None)
                    if tb is not None and msg.get_type() != "SET_ATTITUDE_TARGET":
                        observe(msg.get_srcSystem(), tb)
                    elif msg.get_type() == "TIMESYNC" and msg.tc1 == 0 and observe_s:
                        observe_s(msg.get_srcSystem(), msg.ts1 * 1e-9)
                lc.on_message(msg)
                est_by_key[key].on_message(msg, now)

    def _pump(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` [wall s] for data, then dispatch it (lockstep clocks)."""
        wait_any_readable(self.links, timeout_s)
        self._receive(self.clock.now_s())

    def _loop(self) -> None:
        period = 1.0 / self.config.setpoint_rate_hz
        self._by_key = (
            {(id(e.link), e.sysid): self.lcs[e.vehicle_id] for e in self.endpoints},
            {(id(e.link), e.sysid): self.estimators[e.vehicle_id] for e in self.endpoints})
        attach = getattr(self.clock, "attach_pump", None)
        if attach is not None:
            # The clock moves only with the vehicles' telemetry, which it pumps while it waits
            # (lockstep: the first tick is the plant's first period boundary).
            attach(self._pump)
            self.clock.sleep_until(getattr(self.clock, "period_s", period))
        t_next = self.clock.now_s()
        t_begin = t_next
        while True:
            now = self.clock.now_s()
            # 1. receive
            self._receive(now)
            # 2. stop request
            if self.stop.is_set and not self.interrupted:
                self.interrupted = True
                why = self.stop.signal_name or "stop requested"
                self._set_cause(ExitStatus.INTERRUPTED,
                                f"interrupted ({why}): every vehicle landed or disarmed")
                for lc in self.lcs.values():
                    lc.request_land(f"interrupted ({why})")
            # 3. lifecycles
            for lc in self.lcs.values():
                lc.step()
                if lc.status.armed:
                    self.armed_any = True
            self._fleet_rules(now, t_begin)
            # 4. states, controller, safety, stream
            states = self._states()
            commands: Mapping[str, tuple[Any, ...]] = {}
            flying = [v for v, lc in self.lcs.items() if lc.phase is Phase.FLYING]
            hold = None
            if self.mission_t0 is not None:
                hold = self._advance_mission_time(now, period)
            if self.mission_t0 is not None and flying and self._hold_stale \
                    and self._last_commands:
                commands = self._last_commands      # vehicles' time stood still: same setpoints
                # ...but the vehicles may not have: a starved companion reading a backlog, or
                # a reference vehicle's clock stuck while the others report, shows them moving
                # on the repeated setpoints.  The limits hold whatever the clock says (a field
                # run had one climb from 1 to 15 m through max_altitude_m 6 in such a hold).
                self._check_limits(now, states)
            elif self.mission_t0 is not None and flying:
                mission_t = self.mission_t
                self.t_end_mission = mission_t
                try:
                    commands = self.controller_step(mission_t, states)
                except Exception as exc:  # noqa: BLE001 - any controller bug must land the fleet
                    self._set_cause(ExitStatus.INTERNAL_ERROR,
                                    f"controller_step raised {type(exc).__name__}: {exc}")
                    self._land_all("controller error")
                    commands = {}
                self._last_commands = commands
                self._check_limits(now, states)
                if self.cause is None and (
                        (self.config.mission_duration_s is not None
                         and mission_t >= self.config.mission_duration_s)
                        or (self.is_complete is not None and self.is_complete(mission_t, states))):
                    self._set_cause(ExitStatus.COMPLETED,
                                    f"mission completed after {mission_t:.1f} s")
                    self._land_all("mission complete")
            for vid, lc in self.lcs.items():
                cmd = commands.get(vid)
                if cmd is not None and not isinstance(cmd[0], PositionTarget) \
                        and self._blind(vid, lc, now):
                    cmd = None
                if cmd is None:
                    lc.stream()
                elif isinstance(cmd[0], PositionTarget):
                    lc.stream_position(cmd[0], self.estimators[vid].offset_enu_m)
                    if len(cmd) > 1:
                        lc.set_spray(bool(cmd[1]))
                else:
                    lc.stream(cmd[0], cmd[1])
                    if len(cmd) > 2:
                        lc.set_spray(bool(cmd[2]))
            for lk in self.links:
                lk.service(now)
            if self.on_tick is not None:
                self.on_tick(TickInfo(now, None if self.mission_t0 is None else self.mission_t,
                                      {v: lc.phase for v, lc in self.lcs.items()}, states,
                                      commands, hold))
            if all(lc.terminal for lc in self.lcs.values()):
                return
            t_next += period
            now2 = self.clock.now_s()
            if t_next < now2 - self.config.max_catch_up_periods * period:
                t_next = now2               # far behind: drop the missed periods
            self.clock.sleep_until(t_next)

    def _advance_mission_time(self, now: float, period: float) -> str | None:
        """Advance ``mission_t`` for this tick; the reason if it was held, else None."""
        prev, self._prev_now = self._prev_now, now
        self._hold_stale = False
        if prev is None:
            return None
        dt = now - prev
        limit = self.config.max_mission_step_periods * period
        staleness = getattr(self.clock, "staleness_s", None)
        stale = staleness() if staleness is not None else 0.0
        self._hold_stale = stale > self.config.max_stale_periods * period
        if self._hold_stale:
            step, why = 0.0, (f"no new vehicle time for {stale:.2f} s (telemetry or plant "
                              f"stalled): mission held, last setpoints repeated")
        elif dt > limit:
            step, why = period, (f"the companion ticked {dt:.2f} s late (starved or stalled): "
                                 f"mission held instead of skipping ahead")
        else:
            self.mission_t += dt
            self._holding = False
            return None
        self.mission_t += step
        held = dt - step
        if self._holding and self.holds:
            h = self.holds[-1]
            self.holds[-1] = MissionHold(h.mission_t_s, h.held_s + held, h.ticks + 1, h.reason)
        else:
            self.holds.append(MissionHold(self.mission_t, held, 1, why))
        self._holding = True
        return why

    def _states(self) -> dict[str, VehicleStateEstimate]:
        out = {}
        for vid, est in self.estimators.items():
            if vid in self.lcs and est.has_data and (est.aligned or self.mission_t0 is not None):
                out[vid] = est.estimate()
        return out

    def _land_all(self, reason: str) -> None:
        for lc in self.lcs.values():
            lc.request_land(reason)

    def _lose(self, vid: str, status: ExitStatus, message: str, now: float,
              error: CompanionError | None = None) -> None:
        """Vehicle ``vid`` is out of the formation: land it, hold or land the others."""
        if vid in self.lost:
            return
        self.lost.add(vid)
        self._set_cause(status, message, error)
        self.lcs[vid].request_land(message)
        for other, lc in self.lcs.items():
            if other == vid:
                continue
            if self.config.link_loss_action is LinkLossAction.HOLD:
                lc.request_hold(f"holding: {message}")
            else:
                lc.request_land(f"landing: {message}")
        if self.hold_started_s is None:
            self.hold_started_s = now

    def _fleet_rules(self, now: float, t_begin: float) -> None:
        lcs = self.lcs
        # pre-flight failures: nobody goes on
        for vid, lc in lcs.items():
            if lc.phase is Phase.ABORTED and lc.failure is not None and self.mission_t0 is None \
                    and vid not in self.lost:
                self.lost.add(vid)
                err = lc.failure
                if isinstance(err, OffboardRejectedError):
                    status = ExitStatus.REJECTED
                else:
                    status = ExitStatus.PREFLIGHT_FAILED
                    if isinstance(err, LinkTimeoutError):
                        heard = sorted(lc_sys for lk in self.links for lc_sys in lk.seen_systems)
                        urls = sorted({e.link.url for e in self.endpoints if e.vehicle_id == vid})
                        err = LinkTimeoutError(
                            f"{err.what} on {', '.join(urls)} (systems heard: {heard or 'none'})",
                            err.timeout_s, system_id=err.system_id)
                text = str(err)
                self._set_cause(status, text if text.startswith(f"{vid}:") else f"{vid}: {text}",
                                err)
                self._land_all(f"{vid} failed: {err}")
            elif lc.phase is Phase.SAFING and lc.failure is not None and self.mission_t0 is None \
                    and vid not in self.lost:
                self.lost.add(vid)
                self._set_cause(ExitStatus.REJECTED, f"{vid}: {lc.failure}", lc.failure)
                self._land_all(f"{vid} refused: {lc.failure}")
        if self.mission_t0 is None and self.cause is None:
            if now - t_begin > self.config.preflight_timeout_s:
                slow = [f"{v} ({lc.phase.value})" for v, lc in lcs.items() if not lc.ready]
                if not slow:
                    gate_why = getattr(self.start_gate, "waiting_for", None)
                    slow = [gate_why() if callable(gate_why) else "the start gate"]
                self._set_cause(ExitStatus.PREFLIGHT_FAILED,
                                f"pre-flight not complete after {self.config.preflight_timeout_s:g}"
                                f" s: {', '.join(slow)}")
                self._land_all("pre-flight timeout")
            elif all(lc.ready for lc in lcs.values()) and (
                    self.start_gate is None or self.start_gate()):
                for vid, lc in lcs.items():
                    try:
                        self.estimators[vid].align()
                    except ValueError as exc:
                        self._set_cause(ExitStatus.PREFLIGHT_FAILED, f"pre-flight failed: {exc}")
                        self._land_all(str(exc))
                        return
                    lc.proceed()
        if self.mission_t0 is None and self.cause is None and \
                all(lc.phase is Phase.FLYING for lc in lcs.values()):
            self.mission_t0 = now
        if self.land_request is not None and self.mission_t0 is not None:
            why = self.land_request()
            if why is not None and self.cause is None:
                self._set_cause(ExitStatus.LINK_LOST, why)
                self._land_all(why)
        # in flight: failsafes and silent links
        for vid, lc in lcs.items():
            if vid in self.lost or lc.terminal:
                continue
            if lc.phase is Phase.FAILSAFE:
                self._lose(vid, ExitStatus.PX4_FAILSAFE, f"{vid}: {lc.failure}", now, lc.failure)
            elif lc.phase in (Phase.FLYING, Phase.HOLDING, Phase.LANDING) and lc.link_silent(now):
                err = LinkTimeoutError(f"message from {vid}", self.config.lifecycle.link_timeout_s,
                                       system_id=lc.sysid)
                self._lose(vid, ExitStatus.LINK_LOST, f"{vid}: link silent: {err}", now, err)
        if self.hold_started_s is not None and \
                now - self.hold_started_s >= self.config.hold_before_land_s:
            for lc in lcs.values():
                if lc.phase is Phase.HOLDING:
                    lc.request_land("hold time over")

    def _check_limits(self, now: float, states: Mapping[str, VehicleStateEstimate]) -> None:
        limits = self.config.safety
        for vid, lc in self.lcs.items():
            if lc.phase is not Phase.FLYING or vid not in states or not lc.airborne:
                self.violation_since.pop(vid, None)
                continue
            others = [s for o, s in states.items() if o != vid and self.lcs[o].airborne]
            msg = check_safety(limits, vid, states[vid], others)
            if msg is None:
                self.violation_since.pop(vid, None)
                continue
            t0 = self.violation_since.setdefault(vid, now)
            if now - t0 >= limits.persist_s:
                self._lose(vid, ExitStatus.SAFETY_LANDED, f"safety landing: {msg}", now)

    def _blind(self, vid: str, lc: VehicleLifecycle, now: float) -> bool:
        """Tell whether ``vid`` flies blind now (``RunnerConfig.blind_after_s``); count it."""
        blind = (lc.phase is Phase.FLYING
                 and now - lc.status.last_local_s > self.config.blind_after_s)
        since = self._blind_since.get(vid)
        if blind and since is None:
            self._blind_since[vid] = now
        elif not blind and since is not None:
            self._blind_episodes.setdefault(vid, []).append(now - since)
            del self._blind_since[vid]
        return blind

    def _blind_warning(self, vid: str) -> str | None:
        eps = list(self._blind_episodes.get(vid, []))
        if vid in self._blind_since:
            eps.append(self.clock.now_s() - self._blind_since[vid])
        if not eps:
            return None
        return (f"flew blind {len(eps)}x ({sum(eps):.2f} s in all, longest {max(eps):.2f} s): "
                f"no LOCAL_POSITION_NED for > {self.config.blind_after_s:g} s, level hover "
                "streamed instead of the controller's setpoints")

    # ------------------------------------------------------------------------------------------
    def _result(self) -> FlightResult:
        outcomes = {}
        for vid, lc in self.lcs.items():
            blind = self._blind_warning(vid)
            if blind is not None:
                lc.warnings.append(blind)
            outcomes[vid] = VehicleOutcome(
                vid, lc.sysid, lc.phase, None if lc.failure is None else str(lc.failure),
                lc.end_reason, lc.setpoints_sent, tuple(lc.warnings),
                tuple((t, p.value) for t, p in lc.history),
                None if lc.spray is None else lc.spray.summary())
        if self.cause is None:
            status, message, error = (ExitStatus.INTERNAL_ERROR,
                                      "flight loop ended without a recorded cause", None)
        else:
            status, message, error = self.cause
        not_down = [v for v, lc in self.lcs.items()
                    if lc.phase is Phase.ABORTED and isinstance(lc.failure, LinkTimeoutError)
                    and self.mission_t0 is not None and v not in self.lost]
        if status is ExitStatus.COMPLETED and not_down:
            status = ExitStatus.LAND_TIMEOUT
            message = f"mission completed but no disarm confirmed for {', '.join(not_down)}"
        return FlightResult(status, message, outcomes, self.t_end_mission, self.armed_any, error,
                            tuple(self.holds))
