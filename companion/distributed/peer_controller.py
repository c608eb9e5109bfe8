"""The controller of one companion per drone.

`VehiclePilot` fed by the peer link, plus the start protocol, behind the offboard runner's
hooks (`controller_step`, `on_tick`, `start_gate`, `land_request`).

Start protocol (docs/deployment.md section 8):

* every companion sends HEARTBEAT (component 191) on the peer link 5 times a second:
  ``system_status`` STANDBY until its own vehicle is ready (pre-flight done, streaming
  setpoints), ACTIVE from then on; ``base_mode`` SAFETY_ARMED while its vehicle is armed in
  Offboard;
* `start_gate`: a follower asks for Offboard and arms only once every vehicle of its
  ``receive_from`` row is ACTIVE; the leader once every other vehicle is ACTIVE;
* mission time: the leader starts it (mission time 0) once it and every other vehicle are
  armed in Offboard, and broadcasts T_MISSION / PHASE; a follower's mission time is the
  leader's: ``T_MISSION + (fleet now - stamp)`` of the first plan progress it hears, then runs
  on its own clock.  Until then a vehicle gets the runner's idle setpoint (zero thrust on the
  ground), so all take off together.

In flight: a ``land`` mode of the pilot (neighbour silent for ``land_after_s``) or a peer's
"land all" lands this vehicle (`land_request`); a landing of its own that neither caused
(Ctrl-C, a safety limit, a PX4 failsafe) broadcasts "land all".

Plan hold (a silent vehicle, docs/deployment.md section 8): the plan of the whole fleet stops
(`PlanClock`: braked over a second, then the nominal path stands still) while

* on the leader: any other vehicle is silent (its message older than the age limit) in the
  take-off or coverage phase; the leader's plan progress then says PHASE ``hold``;
* on a follower: the leader's progress says ``hold``, or the leader is silent while some
  other vehicle is still heard (a silent leader, not this follower's own link down).

Everyone then flies its slot of the stopped plan (hover in formation; a vehicle that lost its
neighbours in hold-slot).  When every vehicle is heard again the leader releases the plan and a
follower follows its release (resynced to the leader's plan time); a hold that lasts
``land_after_s`` lands the vehicle, and the leader then sends "land all".
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import time
from typing import Any, Callable, Mapping

import numpy as np

from companion.distributed.peer_link import PeerExchange
from companion.distributed.plan_clock import PlanClock
from companion.distributed.vehicle_pilot import (
    DEFAULT_LAND_AFTER_S,
    DEFAULT_MAX_NEIGHBOUR_AGE_S,
    LAND,
    OK,
    VehiclePilot,
)
from companion.formation.agent import AgentState
from companion.mission.schema import Mission
from companion.offboard.lifecycle import Phase
from companion.pilot import PilotOutput
from companion.plan import FlightPlan
from companion.recording import TickRecorder
from companion.spray import SprayGate
from companion.transport.mavlink_codec import MavState

#: A neighbour stamp this far [s] ahead of the receiver's fleet clock is clock offset (age 0);
#: further ahead it is a fault like a stale one (a companion with a wrong clock).
MAX_CLOCK_LEAD_S = 0.5
_READY_PHASES = (Phase.STREAMING, Phase.OFFBOARD_REQUESTED, Phase.ARMING, Phase.FLYING)
#: Plan phases in which a silent vehicle holds the plan (not in the final descent: a vehicle
#: whose companion finished first goes silent there, and the fleet is landing anyway).
_HOLD_PHASES = ("takeoff", "coverage")
_ZERO_REF = ((0.0, 0.0, 0.0),) * 6 + (0.0,)


def wall_fleet_time() -> Callable[[], float]:
    """Return the fleet clock of hardware: the system clock (GNSS/chrony disciplined).

    Seconds modulo 4e6 (the uint32 ms stamp; it wraps every 46 days -- do not fly across a wrap).
    """
    return lambda: time.time() % 4.0e6


class PeerController:
    """One vehicle's controller with its peer link (module docstring)."""

    def __init__(self, mission: Mission, vehicle_id: str, plan: FlightPlan, peers: PeerExchange,
                 recorder: TickRecorder, fleet_time: Callable[[], float], *,
                 exchange_every: int = 2, heartbeat_period_s: float = 0.2,
                 mission_duration_s: float | None = None,
                 max_neighbour_age_s: float = DEFAULT_MAX_NEIGHBOUR_AGE_S,
                 land_after_s: float = DEFAULT_LAND_AFTER_S,
                 die_at_mission_s: float | None = None) -> None:
        self.pilot = VehiclePilot(mission, vehicle_id, plan,
                                  max_neighbour_age_s=max_neighbour_age_s,
                                  land_after_s=land_after_s)
        self.vehicle_id = vehicle_id
        self.ids = tuple(v.id for v in mission.vehicles)
        self.plan = plan
        self.peers = peers
        self.recorder = recorder
        self.fleet_time = fleet_time
        self.exchange_every = int(exchange_every)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.mission_duration_s = mission_duration_s
        self.die_at_mission_s = die_at_mission_s
        self.gate = SprayGate(mission, plan)
        others = tuple(v for v in self.ids if v != vehicle_id)
        self.need_ready = others if self.pilot.is_leader else self.pilot.sources
        self.others = others
        self.started = False
        self.mission_start_fleet_s = 0.0
        self.mission_t_s: float | None = None
        self.plan_t_s: float | None = None
        self.plan_clock = PlanClock()
        self._resync = False
        self.completed = False
        self.events: list[dict[str, Any]] = []   # mode changes, start, land-all, by mission time
        self._ticks = 0
        self._next_hb = -math.inf
        self._phase: Phase | None = None
        self._last: PilotOutput | None = None
        self._last_row = np.full(9, np.nan)
        self._land_why: str | None = None
        self._land_all_sent = False
        self._mode = OK
        self._done = False

    # --- runner hooks ------------------------------------------------------------------------
    def start_gate(self) -> bool:
        """Return True once every vehicle this one waits for reports ready (ACTIVE)."""
        return all(self.peers.status.get(v, (0, False))[0] == int(MavState.ACTIVE)
                   for v in self.need_ready)

    def waiting_for(self) -> str:
        """Which peers the start gate still waits for (pre-flight timeout message)."""
        slow = [v for v in self.need_ready
                if self.peers.status.get(v, (0, False))[0] != int(MavState.ACTIVE)]
        return f"{self.vehicle_id} waits for the companions of {slow} to report ready"

    def land_request(self) -> str | None:
        """Return a reason to land this vehicle now (neighbour fault, a peer's "land all")."""
        if self._land_why is None and self.peers.receiver.land_all_from is not None:
            self._land_why = f"{self.vehicle_id}: land all from {self.peers.receiver.land_all_from}"
            self._event("land_all_received", by=self.peers.receiver.land_all_from)
        return self._land_why

    def is_complete(self, t_run: float, states) -> bool:
        """Return True at the end of the plan (plan time) or of ``mission_duration_s``."""
        t, tau = self.mission_t_s, self.plan_t_s
        if t is None or tau is None:
            return False
        done = tau >= self.plan.end_s - 0.5  # NAV_LAND for the last half second, as `fly`
        if self.mission_duration_s is not None:
            done = done or t >= self.mission_duration_s
        self.completed = self.completed or done
        return self.completed

    def on_tick(self, info) -> None:
        """Run once per runner tick: peers, HEARTBEAT, pre-start message, the PX4 Land log.

        Reads the peers, sends HEARTBEAT and the pre-start message, and logs the ticks after
        the controller handed over to PX4.
        """
        now = self.fleet_time()
        self.peers.poll()
        phase = info.phases.get(self.vehicle_id)
        self._phase = phase
        if now >= self._next_hb:
            self.peers.send_heartbeat(phase in _READY_PHASES, phase is Phase.FLYING)
            self._next_hb = now + self.heartbeat_period_s
        own = info.states.get(self.vehicle_id)
        if not self.started and own is not None:
            self._ticks += 1
            if self._ticks % self.exchange_every == 0:
                st = _agent_state(0.0, own)
                self.peers.publish(now, self.pilot.agent.initial_message(0.0, st, _ZERO_REF))
                if self.pilot.is_leader:
                    self.peers.publish_progress(now, 0.0, "waiting")
        if (self.started and phase in (Phase.LANDING, Phase.HOLDING, Phase.FAILSAFE)
                and not self._land_all_sent and self._land_why is None and not self.completed):
            self._land_all_sent = True          # Ctrl-C, safety limit, failsafe: tell all
            for _ in range(3):
                self.peers.land_all()
            self._event("land_all_sent", phase=phase.value)
        self._after_controller(info, phase)

    def __call__(self, t_run: float, states: Mapping[str, Any]):
        """Return this vehicle's setpoint (the runner's ``controller_step``)."""
        own = states.get(self.vehicle_id)
        if own is None:
            return {}
        now = self.fleet_time()
        if not self.started and not self._try_start(t_run, now, own):
            return {}
        t = self._mission_time(now)
        self.mission_t_s = t
        if self.die_at_mission_s is not None and t >= self.die_at_mission_s:
            os.kill(os.getpid(), signal.SIGKILL)        # fault injection: a crashed companion
        heard = self._heard(t)
        self._plan_hold(t, now, heard)
        tau, rate, rate_dot = self.plan_clock.advance(t)
        if self._resync and self.plan_clock.running:
            self._resync = False
            pr = self.peers.receiver.progress
            if pr is not None:
                self.plan_clock.sync(t, pr.mission_t_s + (now - pr.stamp_s))
                tau = t - self.plan_clock.offset_s
        self.plan_t_s = tau
        step = self.pilot.step(t, _agent_state(t, own), heard, plan=(tau, rate, rate_dot))
        if step.mode != self._mode:
            self._event("mode", mode=step.mode, stale=list(step.stale))
            self._mode = step.mode
        if step.mode == LAND and self._land_why is None:
            self._land_why = (f"{self.vehicle_id}: neighbour(s) {list(step.stale)} silent for "
                              f"{self.pilot.land_after_s:g} s: landing")
        phase = self.plan.phase(tau)
        self._ticks += 1
        if self._ticks % self.exchange_every == 0:
            self.peers.publish(now, step.output.message)
            if self.pilot.is_leader:
                self.peers.publish_progress(
                    now, tau, "hold" if self.plan_clock.holding else phase)
        self._last = step.output
        self._record(t, phase, own, self._spray(tau, own, step.output))
        c = step.output.command
        return {self.vehicle_id: (float(c.thrust_n), np.asarray(c.euler_d_rad, dtype=float))}

    # --- internals ---------------------------------------------------------------------------
    def _plan_hold(self, t: float, now: float, heard) -> None:
        """Hold or release the fleet's plan, land after a long hold (module docstring)."""
        clock = self.plan_clock
        tau = self.plan_t_s if self.plan_t_s is not None else t
        in_flight = self.plan.phase(tau) in _HOLD_PHASES
        why = None
        if self.pilot.is_leader:
            silent = self.pilot.stale(t, heard, self.others)
            if silent and in_flight:
                why = f"vehicle(s) {list(silent)} silent"
        else:
            leader = self.pilot.leader_id
            pr = self.peers.receiver.progress
            if not self.pilot.stale(t, heard, (leader,)):
                if pr is not None and pr.phase == "hold":
                    why = f"the leader {leader} holds the plan"
            elif in_flight and len(self.pilot.stale(t, heard, self.others)) < len(self.others):
                why = f"the leader {leader} is silent"
            elif clock.holding:
                return            # nobody heard (own link down?): keep the hold as it is
        if why is not None:
            if not clock.holding:
                clock.hold(t)
                self._event("plan_hold", why=why)
            assert clock.held_since_s is not None
            if t - clock.held_since_s >= self.pilot.land_after_s and self._land_why is None:
                self._land_why = (f"{self.vehicle_id}: plan held {self.pilot.land_after_s:g} s "
                                  f"({why}): landing")
                self._event("plan_hold_land", why=why)
                if self.pilot.is_leader and not self._land_all_sent:
                    self._land_all_sent = True
                    for _ in range(3):
                        self.peers.land_all()
                    self._event("land_all_sent", phase="plan_hold")
        elif clock.holding:
            clock.release()
            self._resync = not self.pilot.is_leader
            self._event("plan_release")

    def _mission_time(self, fleet_now: float) -> float:
        """Return mission time: fleet time since the leader's start (never backwards).

        Not the runner's mission time: that one is held while this companion is starved, and
        the plan of every companion must follow the one fleet clock the stamps are in.
        """
        t = fleet_now - self.mission_start_fleet_s
        if self.mission_t_s is not None and t < self.mission_t_s:
            t = self.mission_t_s
        return t

    def _heard(self, t: float):
        """Return the peers' latest messages in mission time.

        A stamp up to ``MAX_CLOCK_LEAD_S`` ahead of this companion's clock (the companions'
        clocks differ by that much) counts as age 0, not as a fault.
        """
        heard = self.peers.heard(self.mission_start_fleet_s)
        for vid, m in heard.items():
            if t < m.t_s <= t + MAX_CLOCK_LEAD_S:
                heard[vid] = dataclasses.replace(m, t_s=t)
        return heard

    def _try_start(self, t_run: float, now: float, own) -> bool:
        if self.pilot.is_leader:
            armed = all(self.peers.status.get(v, (0, False))[1] for v in self.others)
            if not armed:
                return False
            t = 0.0
        else:
            pr = self.peers.receiver.progress
            if pr is None or pr.phase == "waiting":
                return False
            t = pr.mission_t_s + (now - pr.stamp_s)
        heard = self.peers.heard(now - t)
        if any(v not in heard for v in self.others):
            return False
        self.mission_start_fleet_s = now - t
        self.pilot.reset(t, _agent_state(t, own), heard)
        self.started = True
        self._event("start", fleet_s=now)
        return True

    def _spray(self, t: float, own, out: PilotOutput) -> np.ndarray:
        """Decide the boom flag of this vehicle as `companion fly` does.

        The others' rows are NaN: their flags are theirs to log.
        """
        i = self.ids.index(self.vehicle_id)
        pos = np.full((len(self.ids), 2), np.nan)
        vel = pos.copy()
        ref = pos.copy()
        pos[i] = own.pos_enu_m[0:2]
        vel[i] = own.vel_enu_m_s[0:2]
        ref[i] = out.reference.pos_enu_m[0:2]
        flags = np.zeros(len(self.ids), dtype=bool)
        flags[i] = bool(self.gate.decide(t, pos, vel, ref)[i])
        return flags

    def _record(self, t: float, phase: str, own, spray: np.ndarray | None = None) -> None:
        assert self._last is not None
        if spray is None:
            spray = np.zeros(len(self.ids), dtype=bool)
        rows = np.full((len(self.ids), 9), np.nan)
        r = self._last_row
        r[0:3] = own.pos_enu_m
        r[3:6] = own.vel_enu_m_s
        r[6:9] = own.euler_rad
        rows[self.ids.index(self.vehicle_id)] = r
        # only this vehicle's rows are kept (vehicle_companion.OwnLogStream); the others are
        # filled with this vehicle's output so that the fleet recorder can run
        self.recorder.record(t, phase, spray, rows, {v: self._last for v in self.ids})

    def _after_controller(self, info, phase) -> None:
        """After the handover to PX4 (Land): log on (``px4_land``) until landed."""
        if not self.started or self._done or self._last is None:
            return
        if phase not in (Phase.LANDING, Phase.LANDED, Phase.ABORTED, Phase.HOLDING):
            return
        own = info.states.get(self.vehicle_id)
        t = self.fleet_time() - self.mission_start_fleet_s
        if own is None or (self.mission_t_s is not None and t <= self.mission_t_s):
            return
        self.mission_t_s = t
        if phase in (Phase.LANDED, Phase.ABORTED):
            self._record(t, "landed", own)
            self._done = True
        else:
            self._record(t, "px4_land", own)

    def _event(self, kind: str, **kw: Any) -> None:
        self.events.append({"event": kind, "mission_t_s": self.mission_t_s, **kw})


def _agent_state(t: float, s) -> AgentState:
    return AgentState(t, [float(x) for x in s.pos_enu_m], [float(x) for x in s.vel_enu_m_s],
                      [float(x) for x in s.euler_rad])
