"""FormationPilot: guidance + formation control for every vehicle of a mission, one tick at a time.

The same object drives `companion sim` (states from the in-process plant) and `companion fly`
(states from MAVLink telemetry).  Per tick, in graph order (leader first):

1. leader nominal point from the mission path ``p(t)``; the leader's APF shaper turns it
   into the leader reference ``r_0`` (its detour is in ``r_0``, deflection sent as zero, so
   the followers copy the leader's detour and keep the line formation around it);
2. follower ``i``'s nominal slot is ``r_0 + delta_i``; its own APF shaper adds the deflection
   ``Delta_i`` for the obstacles near its track (passing on the side away from the leader);
3. each :class:`FormationAgent` gets its own telemetry, its own reference and the messages
   of its graph neighbours only, and returns the attitude/thrust setpoint and its message.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from companion.formation.agent import (
    AgentReference, AgentState, AttitudeThrustCommand, FormationAgent, NeighbourMessage,
)
from companion.formation.graph import FormationGraph
from companion.guidance.apf import ApfShaper, ShapedReference, ShaperState
from companion.mission.schema import Mission
from companion.plan import FlightPlan, build_flight_plan, apf_params_for, position_params_for


@dataclass(frozen=True, slots=True)
class PilotOutput:
    """One vehicle's result of a tick: the setpoint and what produced it."""

    command: AttitudeThrustCommand
    reference: ShapedReference
    message: NeighbourMessage


class FormationPilot:
    """All vehicles' guidance and formation control (each agent still sees only its row)."""

    def __init__(self, mission: Mission, plan: FlightPlan | None = None) -> None:
        self.mission = mission
        self.plan = plan if plan is not None else build_flight_plan(mission)
        self.vehicle_ids = tuple(v.id for v in mission.vehicles)
        self.leader_id = next(v.id for v in mission.vehicles if v.role == "leader")
        self.graph = FormationGraph.from_receive_map(self.leader_id, mission.formation.receive_map())
        self.order = self._graph_order()
        offsets = {o.vehicle_id: tuple(o.offset_enu_m) for o in mission.formation.offsets}
        self.offsets_enu_m = offsets
        pos_params = position_params_for(mission)
        apf_params = apf_params_for(mission)
        self.yaw_d_rad = math.radians(mission.control.yaw_deg)
        self.agents: dict[str, FormationAgent] = {
            vid: FormationAgent.from_graph(self.graph, vid, nominal_offset_enu_m=offsets[vid],
                                           params=pos_params)
            for vid in self.vehicle_ids}
        self.shapers: dict[str, ApfShaper] = {
            vid: ApfShaper(self.plan.apf_obstacles, apf_params,
                           side_hint_xy=(offsets[vid][0], offsets[vid][1]))
            for vid in self.vehicle_ids}
        self._shaper_state: dict[str, ShaperState] = {}
        self._messages: dict[str, NeighbourMessage] = {}
        self._listeners = {vid: tuple(self.graph.neighbours(vid)) for vid in self.vehicle_ids}

    def _graph_order(self) -> tuple[str, ...]:
        """Leader first, then followers once all their sources are placed (the graph is
        validated to be rooted at the leader, so this terminates)."""
        placed = [self.leader_id]
        rest = [v for v in self.vehicle_ids if v != self.leader_id]
        while rest:
            for vid in list(rest):
                if all(src in placed for src in self.graph.neighbours(vid)):
                    placed.append(vid)
                    rest.remove(vid)
        return tuple(placed)

    def reset(self, t_s: float, states: Mapping[str, AgentState]) -> None:
        """Start a flight at ``t_s`` from the given states (zero deflections, fresh laws)."""
        for vid in self.vehicle_ids:
            self.agents[vid].reset()
            self._shaper_state[vid] = self.shapers[vid].initial_state(t_s)
        self._messages = {}
        for vid in self.order:
            ref = self._zero_ref(self.plan.nominal(t_s), vid)
            self._messages[vid] = self.agents[vid].initial_message(t_s, states[vid], ref)

    def _zero_ref(self, nominal, vid):
        p, v, a = nominal
        o = self.offsets_enu_m[vid]
        return AgentReference((p[0] + o[0], p[1] + o[1], p[2] + o[2]), v, a,
                              (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw_d_rad)

    def step(self, t_s: float, states: Mapping[str, AgentState]) -> dict[str, PilotOutput]:
        """One control tick for all vehicles; ``states`` holds every vehicle's telemetry."""
        p0, v0, a0 = self.plan.nominal(t_s)
        out: dict[str, PilotOutput] = {}
        r0 = None
        zero = (0.0, 0.0, 0.0)
        for vid in self.order:
            shaper = self.shapers[vid]
            if vid == self.leader_id:
                st, ref = shaper.step(self._shaper_state[vid], t_s, p0, v0, a0)
                r0 = ref
                agent_ref = AgentReference(ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2,
                                           zero, zero, zero, self.yaw_d_rad)
            else:
                o = self.offsets_enu_m[vid]
                nom = (r0.pos_enu_m[0] + o[0], r0.pos_enu_m[1] + o[1], r0.pos_enu_m[2] + o[2])
                st, ref = shaper.step(self._shaper_state[vid], t_s, nom, r0.vel_enu_m_s,
                                      r0.acc_enu_m_s2)
                agent_ref = AgentReference(ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2,
                                           ref.delta_pos_enu_m, ref.delta_vel_enu_m_s,
                                           ref.delta_acc_enu_m_s2, self.yaw_d_rad)
            self._shaper_state[vid] = st
            inbox = {src: self._messages[src] for src in self._listeners[vid]}
            cmd, msg = self.agents[vid].update(t_s, states[vid], agent_ref, inbox)
            self._messages[vid] = msg
            out[vid] = PilotOutput(cmd, ref, msg)
        return out

    def hover_command(self, vid: str) -> np.ndarray:
        """Collective thrust [N] that holds vehicle ``vid`` in hover (for lifecycles)."""
        m = self.mission.vehicle_model
        return np.array([m.mass_kg * m.gravity_m_s2])
