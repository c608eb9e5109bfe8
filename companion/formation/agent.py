"""Per-vehicle distributed formation controller: own state + graph neighbours' messages only.

One :class:`FormationAgent` runs on (or for) one vehicle.  Each control tick::

    cmd, msg = agent.update(t_s, own_state, own_reference, messages)

``messages`` maps a vehicle id to the latest :class:`NeighbourMessage` of that vehicle and
must hold exactly the agent's graph neighbours (its row of eq. 35); a message from any other
vehicle is rejected with :class:`NonNeighbourMessageError`, a missing one with
:class:`MissingNeighbourMessageError`.  That is what makes the law distributed: the agent never
sees the graph beyond its own row, and never sees any other vehicle's data.  ``msg`` is what
this vehicle broadcasts to the vehicles that receive from it.

Message content (see ``docs/notes/formation.md``):

* ``pos_enu_m``, ``vel_enu_m_s``: the sender's own telemetry at ``t_s``.
* ``acc_enu_m_s2``: the sender's *commanded* acceleration, i.e. what it expects its
  acceleration to be: the saturated virtual input minus the modelled drag,
  ``f_sat - (k/m) v`` (the wind and the attitude loop lag are not in it).  This is the
  neighbour acceleration ``xi_j''`` of (15)/(19).
* ``offset_enu_m``, ``offset_vel``, ``offset_acc``: the sender's formation offset
  ``o_j = delta_j + Delta_j(t)`` [m; m/s; m/s^2, ENU] and its derivatives: nominal slot relative
  to the leader's nominal path plus its own APF deflection.  The leader sends ``Delta_0``
  (``delta_0 = 0``), so followers do *not* copy the leader's obstacle detour; to make them copy
  it, give the leader a zero deflection and put the detour in its reference ``r_0`` only.

Messages may be older than the tick (agents running in parallel see last tick's messages):
by default each is predicted to ``t_s`` with the sender's velocity and commanded acceleration,
which removes the ``v * dt`` lag that would otherwise add up along the graph.

``own_reference`` is ``(r, r_dot, r_ddot, Delta, Delta_dot, Delta_ddot, yaw_d)``
(:class:`AgentReference`): the leader tracks ``r`` (``e_0 = xi_0 - r_0``); a follower's error
is built from neighbour messages and its own offset ``delta_i + Delta_i``, its ``r`` is used
only for the tracking-error diagnostic ``xi_i - r_i``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from companion.formation.graph import FormationGraph
from companion.formation.position import (
    PositionSmcMemory,
    PositionSmcParams,
    Vec3,
    memory_from_row,
    vec3,
)
from companion.formation.position_law import (
    LAW_N_OUT,
    OUT_E,
    OUT_EDOT,
    OUT_F,
    OUT_GAINS,
    OUT_MSG_ACC,
    OUT_PITCH,
    OUT_ROLL,
    OUT_S,
    OUT_SAT,
    OUT_THRUST,
    OUT_TRACK,
    agent_law_kernel,
)

_ZERO3: Vec3 = (0.0, 0.0, 0.0)
# the one law (compiled inside `companion sim`'s tick), run as plain Python on Python floats
_agent_law = agent_law_kernel.py_func


class AgentMessageError(ValueError):
    """A message set that the agent cannot use; ``vehicle_id`` names the receiving agent."""

    def __init__(self, message: str, vehicle_id: str):
        super().__init__(message)
        self.vehicle_id = vehicle_id


class NonNeighbourMessageError(AgentMessageError):
    """A message from a vehicle that is not this agent's graph neighbour (or mislabelled)."""


class MissingNeighbourMessageError(AgentMessageError):
    """A graph neighbour's message is missing."""


class StaleMessageError(AgentMessageError):
    """A neighbour message is older than ``max_message_age_s`` (or from the future)."""


@dataclass(frozen=True, slots=True)
class AgentState:
    """What telemetry gives the agent about its own vehicle.

    ``t_s`` [s]; ``pos_enu_m`` [m; ENU]; ``vel_enu_m_s`` [m/s; ENU]; ``euler_rad`` (roll,
    pitch, yaw) [rad; FLU body in ENU, Z-Y-X].  Any length-3 sequences.
    """

    t_s: float
    pos_enu_m: Sequence[float]
    vel_enu_m_s: Sequence[float]
    euler_rad: Sequence[float]


#: a 3-vector: a sequence of floats or a (3,) array (guidance hands over arrays)
Vec3Like = Sequence[float] | np.ndarray


class AgentReference(NamedTuple):
    """Own reference from guidance: ``(r, r_dot, r_ddot, Delta, Delta_dot, Delta_ddot, yaw_d)``.

    ``pos/vel/acc`` [m, m/s, m/s^2; ENU] = r_i and derivatives (APF-shaped, absolute);
    ``deflection_*`` = Delta_i = r_i - nominal_i and derivatives (APF layer); ``yaw_d_rad``.
    A plain 7-tuple in this order works too.
    """

    pos_enu_m: Vec3Like
    vel_enu_m_s: Vec3Like
    acc_enu_m_s2: Vec3Like
    deflection_enu_m: Vec3Like
    deflection_vel_enu_m_s: Vec3Like
    deflection_acc_enu_m_s2: Vec3Like
    yaw_d_rad: float


@dataclass(frozen=True, slots=True)
class NeighbourMessage:
    """What a vehicle broadcasts each tick (module docstring: meaning of each field).

    ``offset_vel`` [m/s; ENU] and ``offset_acc`` [m/s^2; ENU] are the derivatives of
    ``offset_enu_m``.
    """

    vehicle_id: str
    t_s: float
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    acc_enu_m_s2: Vec3
    offset_enu_m: Vec3
    offset_vel: Vec3
    offset_acc: Vec3


@dataclass(frozen=True, slots=True)
class AttitudeThrustCommand:
    """Setpoint for the attitude loop plus the law's internals for logging.

    ``thrust_n`` [N] collective thrust; ``euler_d_rad`` (roll_d, pitch_d, yaw_d) [rad];
    ``acc_cmd_enu_m_s2`` saturated virtual input f [m/s^2; ENU]; ``saturated``: tilt/thrust
    limit active; ``sliding_s`` [m/s] per axis; ``adaptive_gains`` ((k1, k2) per axis);
    ``formation_error_enu_m`` e of (11) [m]; ``formation_error_rate_enu_m_s`` e' [m/s];
    ``tracking_error_enu_m`` xi - r against the own reference [m].
    """

    t_s: float
    thrust_n: float
    euler_d_rad: Vec3
    acc_cmd_enu_m_s2: Vec3
    saturated: bool
    sliding_s: Vec3
    adaptive_gains: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    formation_error_enu_m: Vec3
    formation_error_rate_enu_m_s: Vec3
    tracking_error_enu_m: Vec3


class FormationAgent:
    """Distributed AIFTSMC position controller of one vehicle (owns its law memory).

    Parameters
    ----------
    vehicle_id : str
        This vehicle.
    neighbour_weights : Mapping[str, float]
        Its row of the graph: ``{source_id: a_ij or b_i}``; empty for the leader.
    is_leader : bool
        The leader tracks ``own_reference`` (b = 1) and must have no neighbours.
    nominal_offset_enu_m : (3,) [m; ENU]
        delta_i, slot relative to the leader's nominal path (must be 0 for the leader).
    params : PositionSmcParams
    max_message_age_s : float or None
        If set, messages older than this (or newer than ``t_s``) raise :class:`StaleMessageError`.
    extrapolate_messages : bool
        Predict each neighbour message from its ``t_s`` to this tick with its own velocity and
        commanded acceleration (constant-acceleration model) before using it.
    """

    def __init__(self, vehicle_id: str, neighbour_weights: Mapping[str, float], *,
                 is_leader: bool, nominal_offset_enu_m: Sequence[float] = _ZERO3,
                 params: PositionSmcParams | None = None,
                 max_message_age_s: float | None = None, extrapolate_messages: bool = True):
        self.vehicle_id = vehicle_id
        self.extrapolate_messages = bool(extrapolate_messages)
        self.is_leader = bool(is_leader)
        self.neighbour_weights: Mapping[str, float] = MappingProxyType(
            {str(k): float(w) for k, w in neighbour_weights.items()})
        self.nominal_offset_enu_m = vec3(nominal_offset_enu_m)
        self.params = params if params is not None else PositionSmcParams()
        self.max_message_age_s = max_message_age_s
        if self.is_leader:
            if self.neighbour_weights:
                raise ValueError(f"{vehicle_id}: the leader must have no neighbours, got "
                                 f"{sorted(self.neighbour_weights)}")
            if any(c != 0.0 for c in self.nominal_offset_enu_m):
                raise ValueError(f"{vehicle_id}: the leader's nominal offset must be 0 "
                                 f"(delta_0 = 0), got {self.nominal_offset_enu_m}")
        else:
            if not self.neighbour_weights:
                raise ValueError(f"{vehicle_id}: a follower needs at least one neighbour")
            if vehicle_id in self.neighbour_weights:
                raise ValueError(f"{vehicle_id}: a vehicle cannot be its own neighbour")
            if any(not (math.isfinite(w) and w > 0.0) for w in self.neighbour_weights.values()):
                raise ValueError(f"{vehicle_id}: neighbour weights must be finite and > 0")
        self._memory = PositionSmcMemory.initial(self.params)
        self._last_t_s: float | None = None

    @classmethod
    def from_graph(cls, graph: FormationGraph, vehicle_id: str,
                   nominal_offset_enu_m: Sequence[float] = _ZERO3,
                   params: PositionSmcParams | None = None,
                   max_message_age_s: float | None = None,
                   extrapolate_messages: bool = True) -> FormationAgent:
        """Build the agent of *vehicle_id*: it takes only that vehicle's row of *graph*."""
        return cls(vehicle_id, graph.neighbours(vehicle_id),
                   is_leader=vehicle_id == graph.leader_id,
                   nominal_offset_enu_m=nominal_offset_enu_m, params=params,
                   max_message_age_s=max_message_age_s,
                   extrapolate_messages=extrapolate_messages)

    @property
    def memory(self) -> PositionSmcMemory:
        """Current law memory (integrals, adaptive gains)."""
        return self._memory

    def reset(self, memory: PositionSmcMemory | None = None) -> None:
        """Restart the law (new flight): initial or given memory, no previous tick."""
        self._memory = memory if memory is not None else PositionSmcMemory.initial(self.params)
        self._last_t_s = None

    @property
    def last_update_s(self) -> float | None:
        """Time of the last :meth:`update` (None before the first one)."""
        return self._last_t_s

    def restore(self, memory: PositionSmcMemory, last_update_s: float | None) -> None:
        """Set the law memory and the time of the last update.

        This is the hand-over from a compiled fast path that ran this agent's law on arrays
        (see `FormationPilot.step_rows`).
        """
        self._memory = memory
        self._last_t_s = None if last_update_s is None else float(last_update_s)

    def _offset(self, ref: Sequence) -> tuple[Vec3, Vec3, Vec3]:
        d = vec3(ref[3])
        n = self.nominal_offset_enu_m
        return (n[0] + d[0], n[1] + d[1], n[2] + d[2]), vec3(ref[4]), vec3(ref[5])

    def initial_message(self, t_s: float, own_state: AgentState,
                        own_reference: Sequence) -> NeighbourMessage:
        """Message to seed the neighbours with before the first tick (zero commanded accel)."""
        o, ov, oa = self._offset(own_reference)
        return NeighbourMessage(self.vehicle_id, float(t_s), vec3(own_state.pos_enu_m),
                                vec3(own_state.vel_enu_m_s), _ZERO3, o, ov, oa)

    def update(self, t_s: float, own_state: AgentState, own_reference: Sequence,
               messages: Mapping[str, NeighbourMessage]
               ) -> tuple[AttitudeThrustCommand, NeighbourMessage]:
        """One control tick: attitude/thrust setpoint and this vehicle's outgoing message."""
        vid = self.vehicle_id
        weights = self.neighbour_weights
        terms = []
        for src, msg in messages.items():
            w = weights.get(src)
            if w is None:
                raise NonNeighbourMessageError(
                    f"{vid}: got a message from {src!r}, which is not a graph neighbour "
                    f"(neighbours: {sorted(weights) or 'none, leader'})", vid)
            if msg.vehicle_id != src:
                raise NonNeighbourMessageError(
                    f"{vid}: message filed under {src!r} was sent by {msg.vehicle_id!r}", vid)
            if self.max_message_age_s is not None:
                age = t_s - msg.t_s
                if not 0.0 <= age <= self.max_message_age_s:
                    raise StaleMessageError(
                        f"{vid}: message from {src!r} has age {age:.4f} s outside "
                        f"[0, {self.max_message_age_s}] s", vid)
            pj, vj, aj = vec3(msg.pos_enu_m), vec3(msg.vel_enu_m_s), vec3(msg.acc_enu_m_s2)
            oj, ovj, oaj = vec3(msg.offset_enu_m), vec3(msg.offset_vel), vec3(msg.offset_acc)
            age = t_s - msg.t_s
            if age > 0.0 and self.extrapolate_messages:
                # constant-acceleration prediction to this tick (messages are one tick old
                # when agents run in parallel): removes the v*dt lag of the formation
                h = 0.5 * age * age
                pj = (pj[0] + vj[0] * age + aj[0] * h, pj[1] + vj[1] * age + aj[1] * h,
                      pj[2] + vj[2] * age + aj[2] * h)
                vj = (vj[0] + aj[0] * age, vj[1] + aj[1] * age, vj[2] + aj[2] * age)
                oj = (oj[0] + ovj[0] * age + oaj[0] * h, oj[1] + ovj[1] * age + oaj[1] * h,
                      oj[2] + ovj[2] * age + oaj[2] * h)
                ovj = (ovj[0] + oaj[0] * age, ovj[1] + oaj[1] * age, ovj[2] + oaj[2] * age)
            terms.append((w, *pj, *vj, *aj, *oj, *ovj, *oaj))
        if len(terms) != len(weights):
            missing = sorted(set(weights) - set(messages))
            raise MissingNeighbourMessageError(
                f"{vid}: no message from neighbour(s) {missing}", vid)

        pos = vec3(own_state.pos_enu_m)
        vel = vec3(own_state.vel_enu_m_s)
        r, r_dot, r_ddot = vec3(own_reference[0]), vec3(own_reference[1]), vec3(own_reference[2])
        yaw_d = float(own_reference[6])
        o, ov, oa = self._offset(own_reference)
        if self.is_leader:
            own_off = (0.0,) * 9
            terms = [(1.0, *r, *r_dot, *r_ddot, *_ZERO3, *_ZERO3, *_ZERO3)]
        # tuples, not lists: the kernel hands them to compiled helpers without reflection
        else:
            own_off = (*o, *ov, *oa)

        last = self._last_t_s
        dt_s = 0.0 if last is None else t_s - last
        if dt_s < 0.0:
            raise ValueError(f"{vid}: time went backwards ({last} -> {t_s} s)")
        mem = [*self._memory.integral, *self._memory.k1_hat, *self._memory.k2_hat]
        out = [0.0] * LAW_N_OUT
        code = _agent_law(pos, vel, own_off, tuple(terms), len(terms), r, yaw_d, dt_s, mem,
                          self.params._kernel_row, out)
        if code == 1:
            raise ValueError(f"{vid}: eq. (4) needs f_z + g > 0 (upward thrust)")
        if code != 0:
            raise ValueError(f"{vid}: the neighbour weights must sum to > 0")
        if dt_s > 0.0:
            self._memory = memory_from_row(mem)
        self._last_t_s = t_s
        g = out[OUT_GAINS:OUT_GAINS + 6]   # k1_x, k2_x, k1_y, ...: before this tick's update
        cmd = AttitudeThrustCommand(
            t_s, out[OUT_THRUST], (out[OUT_ROLL], out[OUT_PITCH], yaw_d),
            (out[OUT_F], out[OUT_F + 1], out[OUT_F + 2]), out[OUT_SAT] != 0.0,
            (out[OUT_S], out[OUT_S + 1], out[OUT_S + 2]),
            ((g[0], g[1]), (g[2], g[3]), (g[4], g[5])),
            (out[OUT_E], out[OUT_E + 1], out[OUT_E + 2]),
            (out[OUT_EDOT], out[OUT_EDOT + 1], out[OUT_EDOT + 2]),
            (out[OUT_TRACK], out[OUT_TRACK + 1], out[OUT_TRACK + 2]))
        acc = (out[OUT_MSG_ACC], out[OUT_MSG_ACC + 1], out[OUT_MSG_ACC + 2])
        return cmd, NeighbourMessage(vid, t_s, pos, vel, acc, o, ov, oa)
