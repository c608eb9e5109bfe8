"""The formation pilot of ONE vehicle: what runs on that drone's own companion computer.

`VehiclePilot.step(t, own_state, heard)` computes this vehicle's setpoint from its own state
and the neighbour messages it *heard* (from the exchange, :mod:`companion.transport.
neighbour_exchange`), nothing else:

* the leader's reference ``r_0(t)`` comes from a local copy of the leader's APF shaper (it is a
  function of the mission and mission time only, so every companion computes the same one);
* the consensus terms come from the heard messages of its own ``receive_from`` row;
* the separation layer uses every heard message (as `FormationPilot` does in one process);
* the join and yaw schedules are `FormationPilot`'s, gated on this vehicle's own heading only
  (the others' headings are not on the wire).

Neighbour fault: a message of the ``receive_from`` row older than ``max_neighbour_age_s`` (or
missing) switches the vehicle to *hold slot*: it tracks its own slot of the plan (``r_0(t)``
plus its offset and deflection) with the same AIFTSMC law as a leader would (its law memory
carried over), and keeps broadcasting its real offset so that its own listeners stay in
formation.  If the fault lasts ``land_after_s``, `step` reports ``"land"``: the caller lands
the vehicle.  A fresh message ends the hold (back to consensus, memory carried over).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from companion.distributed.plan_clock import time_scaled
from companion.formation.agent import (
    AgentReference,
    AgentState,
    FormationAgent,
    NeighbourMessage,
)
from companion.guidance.apf import ShapedReference, ShaperState
from companion.mission.schema import Mission
from companion.pilot import _MSG_COLS, FormationPilot, PilotOutput, separation_shift
from companion.plan import FlightPlan

#: Default limit of a neighbour message's age [s] before it is a fault (20 ticks at 100 Hz;
#: the exchange delay table in docs/deployment.md flies 200 ms of delay within it).
DEFAULT_MAX_NEIGHBOUR_AGE_S = 0.25
#: Default time in hold-slot before the vehicle is landed [s].
DEFAULT_LAND_AFTER_S = 5.0
#: How far [s] the separation layer predicts a *silent* vehicle (message older than the age
#: limit) along its last velocity; then it stays there.  A companion that died leaves its PX4
#: on the last setpoint for COM_OF_LOSS_T (0.5 s here) and then in Land, which brakes and
#: descends in place: extrapolating on would move the obstacle away from where it is.
SILENT_PREDICTION_S = 1.0

OK, HOLD, LAND = "ok", "hold", "land"


@dataclass(frozen=True, slots=True)
class VehicleStep:
    """One tick of one vehicle: its output, its mode and which neighbours were stale.

    The output is setpoint, reference and outgoing message; the mode ``ok`` / ``hold`` /
    ``land``.
    """

    output: PilotOutput
    mode: str
    stale: tuple[str, ...]


class VehiclePilot:
    """Guidance + formation control of ``vehicle_id`` alone (module docstring)."""

    def __init__(self, mission: Mission, vehicle_id: str, plan: FlightPlan | None = None, *,
                 max_neighbour_age_s: float = DEFAULT_MAX_NEIGHBOUR_AGE_S,
                 land_after_s: float = DEFAULT_LAND_AFTER_S) -> None:
        # the fleet pilot supplies the schedule, plan, offsets and parameters; this object
        # only ever uses its own vehicle's agent and shaper and the leader's shaper
        self._fp = FormationPilot(mission, plan)
        if vehicle_id not in self._fp.vehicle_ids:
            raise ValueError(f"vehicle {vehicle_id!r} is not in the mission "
                             f"(vehicles: {list(self._fp.vehicle_ids)})")
        if not max_neighbour_age_s > 0.0:
            raise ValueError(f"max_neighbour_age_s must be > 0, got {max_neighbour_age_s}")
        self.vehicle_id = vehicle_id
        self.plan = self._fp.plan
        self.leader_id = self._fp.leader_id
        self.is_leader = vehicle_id == self.leader_id
        self.index = self._fp.vehicle_ids.index(vehicle_id)
        self.sources = tuple(self._fp.graph.neighbours(vehicle_id))
        self.max_neighbour_age_s = float(max_neighbour_age_s)
        self.land_after_s = float(land_after_s)
        self.agent = self._fp.agents[vehicle_id]
        self._hold_agent = FormationAgent(vehicle_id, {}, is_leader=True,
                                          params=self.agent.params)
        self._own_shaper = self._fp.shapers[vehicle_id]
        self._lead_shaper = self._fp.shapers[self.leader_id]
        self._own_st: ShaperState | None = None
        self._lead_st: ShaperState | None = None
        self._last_msg: NeighbourMessage | None = None
        self.fault_since_s: float | None = None
        self.mode = OK

    def reset(self, t_s: float, own: AgentState, heard: Mapping[str, NeighbourMessage]) -> None:
        """Start at mission time ``t_s``.

        ``heard`` must hold a message of every other vehicle (their initial broadcast: a
        follower waits for them before it arms).
        """
        fp = self._fp
        missing = [v for v in fp.vehicle_ids if v != self.vehicle_id and v not in heard]
        if missing:
            raise ValueError(f"{self.vehicle_id}: cannot start without a message of {missing}")
        states = {}
        for vid in fp.vehicle_ids:
            if vid == self.vehicle_id:
                states[vid] = own
            else:
                m = heard[vid]      # yaw is not on the wire: its own boot yaw stands in
                states[vid] = AgentState(t_s, m.pos_enu_m, m.vel_enu_m_s, own.euler_rad)
        fp.reset(t_s, states)
        self._own_st = fp._shaper_state[self.vehicle_id]
        self._lead_st = fp._shaper_state[self.leader_id]
        self._last_msg = fp._messages[self.vehicle_id]
        self._hold_agent.reset()
        self.fault_since_s = None
        self.mode = OK

    def _yaws(self, own_yaw: float) -> list[float]:
        ys = [float(y) for y in self._fp.yaw_d_rad]
        ys[self.index] = own_yaw
        return ys

    def _separation_rows(self, t_s: float,
                         heard: Mapping[str, NeighbourMessage]) -> np.ndarray:
        rows = np.zeros((len(self._fp.vehicle_ids), _MSG_COLS))
        rows[:, 1:3] = 1e9       # unheard vehicles: far away (no repulsion from a guess)
        for j, vid in enumerate(self._fp.vehicle_ids):
            m = heard.get(vid)
            if m is not None and vid != self.vehicle_id:
                stamp = m.t_s
                if t_s - stamp > self.max_neighbour_age_s:      # silent: predicted, then kept
                    stamp = t_s - min(t_s - stamp, SILENT_PREDICTION_S)
                rows[j] = (stamp, *m.pos_enu_m, *m.vel_enu_m_s, *m.acc_enu_m_s2,
                           *m.offset_enu_m, *m.offset_vel, *m.offset_acc)
        return rows

    def step(self, t_s: float, own: AgentState,
             heard: Mapping[str, NeighbourMessage], *,
             plan: tuple[float, float, float] | None = None) -> VehicleStep:
        """One control tick of this vehicle (module docstring).

        ``plan`` is ``(tau, s, ds/dt)`` of a :class:`~companion.distributed.plan_clock.
        PlanClock`: the leader's nominal path is sampled at plan time ``tau`` and flown at rate
        ``s``; None flies it at mission time ``t_s``.
        """
        if self._own_st is None or self._lead_st is None:
            raise RuntimeError(f"{self.vehicle_id}: VehiclePilot.step before reset()")
        fp = self._fp
        i = self.index
        fp._schedule(t_s, self._yaws(float(own.euler_rad[2])))
        if plan is None:
            p0, v0, a0 = self.plan.nominal(t_s)
        else:
            p0, v0, a0 = time_scaled(self.plan.nominal(plan[0]), plan[1], plan[2])
        self._lead_st, r0 = self._lead_shaper.step(self._lead_st, t_s, p0, v0, a0)
        yaw_d = float(fp.yaw_d_rad[i])
        zero = (0.0, 0.0, 0.0)
        if self.is_leader:
            self._own_st = self._lead_st
            ref = r0
            agent_ref = AgentReference(ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2,
                                       zero, zero, zero, yaw_d)
        else:
            o = fp.offsets_enu_m[self.vehicle_id]
            j = fp.join[i]
            nom = ((r0.pos_enu_m[0] + o[0]) + j[0], (r0.pos_enu_m[1] + o[1]) + j[1],
                   (r0.pos_enu_m[2] + o[2]) + j[2])
            self._own_st, ref = self._own_shaper.step(self._own_st, t_s, nom,
                                                      r0.vel_enu_m_s + j[3:6],
                                                      r0.acc_enu_m_s2 + j[6:9])
            row = np.array([*own.pos_enu_m, *own.vel_enu_m_s], dtype=np.float64)
            sep = fp._sep
            separation_shift(i, float(t_s), row, self._separation_rows(t_s, heard), fp.sep_prm,
                             sep)
            ref = ShapedReference(
                ref.t_s, ref.pos_enu_m + sep[0:3], ref.vel_enu_m_s + sep[3:6],
                ref.acc_enu_m_s2, (ref.delta_pos_enu_m + j[0:3]) + sep[0:3],
                (ref.delta_vel_enu_m_s + j[3:6]) + sep[3:6], ref.delta_acc_enu_m_s2 + j[6:9],
                ref.clearance_m)
            agent_ref = AgentReference(ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2,
                                       ref.delta_pos_enu_m, ref.delta_vel_enu_m_s,
                                       ref.delta_acc_enu_m_s2, yaw_d)
        stale = self.stale(t_s, heard, self.sources)
        if stale:
            cmd, msg = self._hold(t_s, own, agent_ref)
        else:
            if self.mode != OK:                       # back to consensus, memory carried
                self.agent.restore(self._hold_agent.memory, self._hold_agent.last_update_s)
            self.fault_since_s = None
            self.mode = OK
            cmd, msg = self.agent.update(t_s, own, agent_ref,
                                         {src: heard[src] for src in self.sources})
        self._last_msg = msg
        return VehicleStep(PilotOutput(cmd, ref, msg), self.mode, stale)

    def stale(self, t_s: float, heard: Mapping[str, NeighbourMessage],
              vids) -> tuple[str, ...]:
        """Return the vehicles of ``vids`` without a message at most the age limit old."""
        age = self.max_neighbour_age_s
        return tuple(v for v in vids if v not in heard or not 0.0 <= t_s - heard[v].t_s <= age)

    def _hold(self, t_s: float, own: AgentState, agent_ref: AgentReference):
        if self.mode == OK or self.fault_since_s is None:
            self._hold_agent.restore(self.agent.memory, self.agent.last_update_s)
            self.fault_since_s = float(t_s)
            self.mode = HOLD
        if self.mode == HOLD and t_s - self.fault_since_s >= self.land_after_s:
            self.mode = LAND
        # track the own slot of the plan directly (e = xi - r), the leader's form of the law
        slot = AgentReference(agent_ref.pos_enu_m, agent_ref.vel_enu_m_s,
                              agent_ref.acc_enu_m_s2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                              (0.0, 0.0, 0.0), agent_ref.yaw_d_rad)
        cmd, m = self._hold_agent.update(t_s, own, slot, {})
        o = self.agent.nominal_offset_enu_m
        d = agent_ref.deflection_enu_m
        msg = NeighbourMessage(self.vehicle_id, m.t_s, m.pos_enu_m, m.vel_enu_m_s,
                               m.acc_enu_m_s2, (o[0] + d[0], o[1] + d[1], o[2] + d[2]),
                               _vec3(agent_ref.deflection_vel_enu_m_s),
                               _vec3(agent_ref.deflection_acc_enu_m_s2))
        return cmd, msg

    @property
    def last_message(self) -> NeighbourMessage | None:
        """The message this vehicle broadcast last (its initial one after reset)."""
        return self._last_msg


def _vec3(v) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
