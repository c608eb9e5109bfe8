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
from typing import Any

import numpy as np

from companion.formation.agent import (
    AgentReference,
    AgentState,
    AttitudeThrustCommand,
    FormationAgent,
    NeighbourMessage,
    StaleMessageError,
)
from companion.formation.graph import FormationGraph
from companion.formation.position import PositionSmcMemory
from companion.formation.position_law import (
    LAW_N_OUT,
    OUT_E,
    OUT_EDOT,
    OUT_F,
    OUT_GAINS,
    OUT_MSG_ACC,
    OUT_ROLL,
    OUT_S,
    OUT_SAT,
    OUT_THRUST,
    OUT_TRACK,
    OUT_YAW,
    TERM_COLS,
    agent_law_kernel,
)
from companion.guidance.apf import ApfShaper, ShapedReference, ShaperState, _shaper_kernel
from companion.mission.schema import Mission
from companion.plan import FlightPlan, apf_params_for, build_flight_plan, position_params_for
from flightcore.jit import kernel

# Row layout of `FormationPilot.step_rows` (one row per vehicle, in vehicle_ids order):
# the shaped reference, then the agent law's output (`companion.formation.position_law.OUT_*`).
ROW_REF_POS, ROW_REF_VEL, ROW_REF_ACC = slice(0, 3), slice(3, 6), slice(6, 9)
ROW_DELTA_POS, ROW_DELTA_VEL, ROW_DELTA_ACC = slice(9, 12), slice(12, 15), slice(15, 18)
ROW_CLEARANCE = 18
ROW_LAW = 19
ROW_ACC_CMD = slice(ROW_LAW + OUT_F, ROW_LAW + OUT_F + 3)
ROW_THRUST = ROW_LAW + OUT_THRUST
ROW_EULER_D = slice(ROW_LAW + OUT_ROLL, ROW_LAW + OUT_YAW + 1)
ROW_SATURATED = ROW_LAW + OUT_SAT
ROW_S = slice(ROW_LAW + OUT_S, ROW_LAW + OUT_S + 3)
ROW_GAINS = slice(ROW_LAW + OUT_GAINS, ROW_LAW + OUT_GAINS + 6)  # k1_x, k2_x, k1_y, ...
ROW_FORM_ERR = slice(ROW_LAW + OUT_E, ROW_LAW + OUT_E + 3)
ROW_FORM_ERR_RATE = slice(ROW_LAW + OUT_EDOT, ROW_LAW + OUT_EDOT + 3)
ROW_TRACK_ERR = slice(ROW_LAW + OUT_TRACK, ROW_LAW + OUT_TRACK + 3)
ROW_MSG_ACC = slice(ROW_LAW + OUT_MSG_ACC, ROW_LAW + OUT_MSG_ACC + 3)
ROW_COLS = ROW_LAW + LAW_N_OUT

# message row: t_s, pos (3), vel (3), acc (3), offset (3), offset_vel (3), offset_acc (3)
_MSG_COLS = 19
_ERR_TIME, _ERR_STALE, _ERR_EQ4 = 1, 2, 3


@kernel
def separation_shift(i, t_s, own_row, msgs, prm, out):
    """Compute follower ``i``'s vehicle-vehicle repulsion: its slot shift and the shift's rate.

    The slot shifts away from every other vehicle closer than ``prm[0]`` (horizontal distance d),
    ``k (d_act - d)^2`` per vehicle (``k = prm[1]``), the sum bounded to ``prm[2]`` m; ``out[0:3]``
    shift [m; ENU, z = 0], ``out[3:6]`` its rate (from the relative velocity).  The other vehicles'
    positions are their latest broadcast messages (``msgs`` rows: t, pos, vel, ...) predicted to
    ``t_s`` with their velocity: every vehicle hears every broadcast for this, not only its graph
    neighbours (a proximity layer, not consensus).  Shared by both pilot paths.
    """
    for k in range(6):
        out[k] = 0.0
    d_act = prm[0]
    gain = prm[1]
    if not (gain > 0.0 and d_act > 0.0):
        return
    for j in range(msgs.shape[0]):
        if j == i:
            continue
        m = msgs[j]
        age = t_s - m[0]
        rx = own_row[0] - (m[1] + m[4] * age)
        ry = own_row[1] - (m[2] + m[5] * age)
        d = math.sqrt(rx * rx + ry * ry)
        if d >= d_act or d < 1e-6:
            continue
        ux = rx / d
        uy = ry / d
        vx = own_row[3] - m[4]
        vy = own_row[4] - m[5]
        dd = ux * vx + uy * vy
        g = gain * (d_act - d) * (d_act - d)
        gd = -2.0 * gain * (d_act - d) * dd
        out[0] += g * ux
        out[1] += g * uy
        out[3] += gd * ux + g * (vx - dd * ux) / d
        out[4] += gd * uy + g * (vy - dd * uy) / d
    mag = math.sqrt(out[0] * out[0] + out[1] * out[1])
    if mag > prm[2]:
        sc = prm[2] / mag
        for k in range(6):
            out[k] = out[k] * sc


@kernel
def _pilot_tick_kernel(t_s, rows, nominal, order, leader, offsets, yaw_d, join, sep_prm, sep,
                       sh_x, sh_t, sh_signs, sh_obs, sh_prm, sh_side,
                       nb_idx, nb_w, nb_n, extrap, max_age,
                       law_prm, law_mem, law_last_t, msgs, out, terms, nom, law_out, own_off):
    """One control tick of every vehicle, in graph order: `FormationPilot.step` on arrays.

    Each vehicle's shaper and agent law get only that vehicle's row of every array and the
    message rows of its graph neighbours (``nb_idx``).  Returns 0, or ``code * 1_000_000 + i``
    for vehicle ``i`` (1: time went backwards, 2: stale message, 3: eq. 4 undefined).
    """
    for oi in range(order.shape[0]):
        i = order[oi]
        dt = t_s - sh_t[i]
        if not dt >= 0.0:
            return 1 * 1000000 + i
        o = out[i]
        if i == leader:
            for k in range(9):
                nom[k] = nominal[k]
        else:
            for k in range(3):
                nom[k] = (out[leader, k] + offsets[i, k]) + join[i, k]
            for k in range(3, 9):
                nom[k] = out[leader, k] + join[i, k]
        _shaper_kernel(sh_x[i], sh_signs[i], dt, nom, sh_obs[i], sh_prm[i], sh_side[i, 0],
                       sh_side[i, 1], law_out)
        sh_t[i] = t_s
        for k in range(6):
            sh_x[i, k] = law_out[k]
        if i == leader:
            for k in range(9):
                o[k] = law_out[10 + k]        # r, r', r''
                o[9 + k] = law_out[k]         # Delta, Delta', Delta''
        else:
            separation_shift(i, t_s, rows[i], msgs, sep_prm, sep)
            for k in range(6):
                o[k] = law_out[10 + k] + sep[k]
                o[9 + k] = (law_out[k] + join[i, k]) + sep[k]
            for k in range(6, 9):
                o[k] = law_out[10 + k]
                o[9 + k] = law_out[k] + join[i, k]
        o[ROW_CLEARANCE] = law_out[9] if sh_obs.shape[1] > 0 else np.inf
        # agent i: own reference and offsets, neighbour terms from its graph row only
        if i == leader:
            for k in range(9):
                own_off[k] = 0.0
            terms[0, 0] = 1.0
            for k in range(9):
                terms[0, 1 + k] = o[k]
                terms[0, 10 + k] = 0.0
            n_terms = 1
        else:
            for k in range(3):
                own_off[k] = offsets[i, k] + o[9 + k]
            for k in range(3, 9):
                own_off[k] = o[9 + k]
            n_terms = nb_n[i]
            for jj in range(n_terms):
                j = nb_idx[i, jj]
                m = msgs[j]
                if max_age[i] >= 0.0:
                    age = t_s - m[0]
                    if not (0.0 <= age <= max_age[i]):
                        return 2 * 1000000 + i
                terms[jj, 0] = nb_w[i, jj]
                for k in range(18):
                    terms[jj, 1 + k] = m[1 + k]
                age = t_s - m[0]
                if age > 0.0 and extrap[i]:
                    h = 0.5 * age * age
                    for k in range(3):
                        terms[jj, 1 + k] = m[1 + k] + m[4 + k] * age + m[7 + k] * h
                        terms[jj, 4 + k] = m[4 + k] + m[7 + k] * age
                        terms[jj, 10 + k] = m[10 + k] + m[13 + k] * age + m[16 + k] * h
                        terms[jj, 13 + k] = m[13 + k] + m[16 + k] * age
        last = law_last_t[i]
        dt_s = 0.0 if np.isnan(last) else t_s - last
        if dt_s < 0.0:
            return 1 * 1000000 + i
        if agent_law_kernel(rows[i, 0:3], rows[i, 3:6], own_off, terms, n_terms, o[0:3], yaw_d[i],
                            dt_s, law_mem[i], law_prm[i], law_out) != 0:
            return 3 * 1000000 + i
        law_last_t[i] = t_s
        for k in range(LAW_N_OUT):
            o[ROW_LAW + k] = law_out[k]
        m = msgs[i]
        m[0] = t_s
        for k in range(3):
            m[1 + k] = rows[i, k]
            m[4 + k] = rows[i, 3 + k]
            m[7 + k] = law_out[OUT_MSG_ACC + k]
        for k in range(9):
            m[10 + k] = own_off[k]
    return 0


@kernel
def _wrap(a: float) -> float:
    """Angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def _minjerk(tau: float) -> tuple[float, float, float]:
    """Return the minimum-jerk blend q(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and 2 derivatives.

    tau is clipped to [0, 1].
    """
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), t2 * (30.0 - 60.0 * tau + 30.0 * t2),
            tau * (60.0 - 180.0 * tau + 120.0 * t2))


# `schedule_kernel`'s parameter vector and state
S_YAW_TARGET, S_TURN, S_T0, S_CLEAR, S_MAX_ERR, S_JOIN_DUR = range(6)
S_STARTED, S_START_ERR = 0, 1       # NaN: the join has not started


@kernel
def schedule_kernel(t_s, yaws, have_yaws, prm, boot_yaw, join_from, yaw_d, join, st):
    """Set the tick's yaw setpoints ``yaw_d`` and join offsets ``join`` in place.

    Yaw: the boot heading, or (``prm[S_YAW_TARGET]`` not NaN) a minimum-jerk turn from it to
    that heading over ``prm[S_TURN]`` s from ``prm[S_T0]``.  Join: each follower holds its start
    offset (relative to the leader) until the formation climbed clear (``prm[S_CLEAR]``), the
    turn ended and every actual heading ``yaws`` (when ``have_yaws``) is within
    ``prm[S_MAX_ERR]`` of its setpoint; then it moves to its slot on a minimum-jerk path of
    ``prm[S_JOIN_DUR]`` s.  ``st``: [join start time, worst heading error then] (NaN before).
    """
    turn = prm[S_TURN]
    tau_y = 1.0 if turn <= 0.0 else min(1.0, max(0.0, (t_s - prm[S_T0]) / turn))
    q_y = _minjerk(tau_y)[0]
    target = prm[S_YAW_TARGET]
    for i in range(yaw_d.shape[0]):
        if math.isnan(target):
            yaw_d[i] = boot_yaw[i]
        else:
            yaw_d[i] = boot_yaw[i] + _wrap(target - boot_yaw[i]) * q_y
    if math.isnan(st[S_STARTED]) and have_yaws and t_s >= max(prm[S_CLEAR], prm[S_T0] + turn):
        err = 0.0
        for i in range(yaw_d.shape[0]):
            e = abs(_wrap(yaws[i] - yaw_d[i]))
            if i == 0 or e > err:
                err = e
        if err <= prm[S_MAX_ERR]:
            st[S_STARTED] = t_s
            st[S_START_ERR] = err
    q = 0.0
    qd = 0.0
    qdd = 0.0
    if not math.isnan(st[S_STARTED]):
        dur = prm[S_JOIN_DUR]
        q, qd, qdd = _minjerk(min(1.0, (t_s - st[S_STARTED]) / dur))
        qd = qd / dur
        qdd = qdd / (dur * dur)
    for i in range(join.shape[0]):
        for k in range(3):
            d0 = join_from[i, k]
            join[i, k] = d0 * (1.0 - q)
            join[i, 3 + k] = -d0 * qd
            join[i, 6 + k] = -d0 * qdd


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
        self.graph = FormationGraph.from_receive_map(self.leader_id,
                                                     mission.formation.receive_map())
        self.order = self._graph_order()
        offsets = {o.vehicle_id: tuple(o.offset_enu_m) for o in mission.formation.offsets}
        self.offsets_enu_m = offsets
        pos_params = position_params_for(mission)
        apf_params = apf_params_for(mission)
        c, g = mission.control, mission.guidance
        # yaw: None = hold each vehicle's boot heading (read at reset); else turn to it
        self.yaw_target_rad = None if c.yaw_deg is None else math.radians(c.yaw_deg)
        self.yaw_slew_rate_rad_s = math.radians(c.yaw_slew_rate_deg_s)
        self.max_heading_error_rad = math.radians(c.max_heading_error_deg)
        self.join_duration_s = float(g.join_duration_s)
        self.join_clear_t_s = self._clear_time(g.join_height_m)
        n = len(self.vehicle_ids)
        # per-tick schedule, shared by both paths (same floats): yaw setpoint per vehicle,
        # join offset (pos, vel, acc) per vehicle, separation parameters and scratch
        self.yaw_d_rad = np.zeros(n)
        self.join = np.zeros((n, 9))
        self.sep_prm = np.array([g.separation_activation_m, g.separation_gain_per_m,
                                 g.separation_max_m], dtype=np.float64)
        self._sep = np.zeros(6)
        self._boot_yaw = np.zeros(n)
        self._join_from = np.zeros((n, 3))
        # schedule_kernel's parameters (S_*) and state [join start, heading error then]
        self.schedule_prm = np.array([math.nan if self.yaw_target_rad is None
                                      else self.yaw_target_rad, 0.0, 0.0, self.join_clear_t_s,
                                      self.max_heading_error_rad, self.join_duration_s])
        self.schedule_state = np.full(2, math.nan)
        self._no_yaws = np.zeros(n)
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
        self._fast: dict[str, Any] | None = None   # arrays of the compiled path (_arrays)
        self._fast_live = False    # True while the arrays, not the objects, hold the state

    @property
    def join_started_s(self) -> float | None:
        """When the followers left their starts for their slots [s] (None: not yet)."""
        v = float(self.schedule_state[S_STARTED])
        return None if math.isnan(v) else v

    @property
    def join_heading_error_rad(self) -> float | None:
        """The worst ``|yaw - yaw_d|`` when the join started [rad] (None: not yet)."""
        v = float(self.schedule_state[S_START_ERR])
        return None if math.isnan(v) else v

    def _graph_order(self) -> tuple[str, ...]:
        """Order the vehicles: leader first, then followers once all their sources are placed.

        The graph is validated to be rooted at the leader, so this terminates.
        """
        placed = [self.leader_id]
        rest = [v for v in self.vehicle_ids if v != self.leader_id]
        while rest:
            for vid in list(rest):
                if all(src in placed for src in self.graph.neighbours(vid)):
                    placed.append(vid)
                    rest.remove(vid)
        return tuple(placed)

    def _clear_time(self, height_m: float) -> float:
        """Return the first plan time [s] the leader's nominal altitude is ``height_m`` up.

        The height is above its start (the formation has climbed clear of the ground); the end
        of take-off if never.
        """
        z0 = self.plan.nominal(0.0)[0][2]
        t, dt = 0.0, 0.01
        while t < self.plan.takeoff_end_s:
            if self.plan.nominal(t)[0][2] - z0 >= height_m:
                return t
            t += dt
        return self.plan.takeoff_end_s

    def reset(self, t_s: float, states: Mapping[str, AgentState]) -> None:
        """Start a flight at ``t_s`` from the given states (zero deflections, fresh laws).

        Reads each vehicle's actual heading (its boot heading) and position: the yaw setpoint
        starts there, and every follower starts its slot offset at where it stands.
        """
        self._fast_live = False
        self.schedule_prm[S_T0] = float(t_s)
        lead = states[self.leader_id].pos_enu_m
        turn = 0.0
        for i, vid in enumerate(self.vehicle_ids):
            st = states[vid]
            self._boot_yaw[i] = float(st.euler_rad[2])
            if self.yaw_target_rad is not None:
                d = _wrap(self.yaw_target_rad - self._boot_yaw[i])
                turn = max(turn, abs(d) / self.yaw_slew_rate_rad_s)
            o = self.offsets_enu_m[vid]
            if vid == self.leader_id:
                self._join_from[i] = 0.0
            else:
                self._join_from[i] = (float(st.pos_enu_m[0]) - float(lead[0]) - o[0],
                                      float(st.pos_enu_m[1]) - float(lead[1]) - o[1], 0.0)
        self.schedule_prm[S_TURN] = turn
        self.schedule_state[:] = math.nan
        self._schedule(t_s, None)
        for vid in self.vehicle_ids:
            self.agents[vid].reset()
            self._shaper_state[vid] = self.shapers[vid].initial_state(t_s)
        self._messages = {}
        for vid in self.order:
            ref = self._zero_ref(self.plan.nominal(t_s), vid)
            self._messages[vid] = self.agents[vid].initial_message(t_s, states[vid], ref)

    def _schedule(self, t_s: float, yaws) -> None:
        """Update the tick's yaw setpoints and join offsets in place (`schedule_kernel`).

        ``yaws``: every vehicle's actual yaw [rad], in ``vehicle_ids`` order (None at reset).
        The yaw setpoint is the boot heading, or a minimum-jerk turn from it to
        ``control.yaw_deg`` at the mean rate ``yaw_slew_rate_deg_s`` starting at reset.  Each
        follower holds its start offset (relative to the leader) until the formation climbed
        ``join_height_m``, the yaw turn ended and every vehicle's heading is within
        ``max_heading_error_deg`` of its setpoint; then it moves to its slot on a minimum-jerk
        path of ``join_duration_s``.
        """
        have = yaws is not None
        y = np.ascontiguousarray(yaws, dtype=np.float64) if have else self._no_yaws
        schedule_kernel(float(t_s), y, have, self.schedule_prm, self._boot_yaw,
                        self._join_from, self.yaw_d_rad, self.join, self.schedule_state)

    def _zero_ref(self, nominal, vid):
        p, v, a = nominal
        o = self.offsets_enu_m[vid]
        i = self.vehicle_ids.index(vid)
        j = self.join[i]
        return AgentReference((p[0] + o[0], p[1] + o[1], p[2] + o[2]), v, a,
                              (j[0], j[1], j[2]), (j[3], j[4], j[5]), (j[6], j[7], j[8]),
                              float(self.yaw_d_rad[i]))

    def step(self, t_s: float, states: Mapping[str, AgentState]) -> dict[str, PilotOutput]:
        """One control tick for all vehicles; ``states`` holds every vehicle's telemetry."""
        if self._fast_live:
            self.sync()
        self._schedule(t_s, [float(states[v].euler_rad[2]) for v in self.vehicle_ids])
        p0, v0, a0 = self.plan.nominal(t_s)
        out: dict[str, PilotOutput] = {}
        r0: ShapedReference | None = None       # the leader's reference (first in graph order)
        zero = (0.0, 0.0, 0.0)
        index = {v: i for i, v in enumerate(self.vehicle_ids)}
        sep = self._sep
        for vid in self.order:
            shaper = self.shapers[vid]
            i = index[vid]
            yaw_d = float(self.yaw_d_rad[i])
            if vid == self.leader_id:
                st, ref = shaper.step(self._shaper_state[vid], t_s, p0, v0, a0)
                r0 = ref
                agent_ref = AgentReference(
                    ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2,
                    zero, zero, zero, yaw_d)
            else:
                if r0 is None:
                    raise RuntimeError(f"{vid} comes before the leader in the graph order")
                o = self.offsets_enu_m[vid]
                j = self.join[i]
                nom = ((r0.pos_enu_m[0] + o[0]) + j[0], (r0.pos_enu_m[1] + o[1]) + j[1],
                       (r0.pos_enu_m[2] + o[2]) + j[2])
                st, ref = shaper.step(self._shaper_state[vid], t_s, nom,
                                      r0.vel_enu_m_s + j[3:6], r0.acc_enu_m_s2 + j[6:9])
                own = states[vid]
                row = np.array([*own.pos_enu_m, *own.vel_enu_m_s], dtype=np.float64)
                separation_shift(i, float(t_s), row, self._message_rows(), self.sep_prm, sep)
                ref = ShapedReference(
                    ref.t_s, ref.pos_enu_m + sep[0:3], ref.vel_enu_m_s + sep[3:6],
                    ref.acc_enu_m_s2, (ref.delta_pos_enu_m + j[0:3]) + sep[0:3],
                    (ref.delta_vel_enu_m_s + j[3:6]) + sep[3:6], ref.delta_acc_enu_m_s2 + j[6:9],
                    ref.clearance_m)
                agent_ref = AgentReference(
                    ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2,
                    ref.delta_pos_enu_m, ref.delta_vel_enu_m_s,
                    ref.delta_acc_enu_m_s2, yaw_d)
            self._shaper_state[vid] = st
            inbox = {src: self._messages[src] for src in self._listeners[vid]}
            cmd, msg = self.agents[vid].update(t_s, states[vid], agent_ref, inbox)
            self._messages[vid] = msg
            out[vid] = PilotOutput(cmd, ref, msg)
        return out

    def _message_rows(self) -> np.ndarray:
        """Return the latest message of every vehicle as rows of the compiled path's layout."""
        rows = np.zeros((len(self.vehicle_ids), _MSG_COLS))
        for i, vid in enumerate(self.vehicle_ids):
            m = self._messages[vid]
            rows[i] = (m.t_s, *m.pos_enu_m, *m.vel_enu_m_s, *m.acc_enu_m_s2,
                       *m.offset_enu_m, *m.offset_vel, *m.offset_acc)
        return rows

    # -- compiled fast path --------------------------------------------------------------------
    def _build_fast(self) -> dict:
        ids = self.vehicle_ids
        index = {vid: i for i, vid in enumerate(ids)}
        n = len(ids)
        deg = max(1, max(len(self._listeners[v]) for v in ids))
        nb_idx = np.full((n, deg), -1, dtype=np.int64)
        nb_w = np.zeros((n, deg))
        nb_n = np.zeros(n, dtype=np.int64)
        extrap = np.zeros(n, dtype=np.bool_)
        max_age = np.full(n, -1.0)
        law_prm = []
        for i, vid in enumerate(ids):
            agent = self.agents[vid]
            srcs = self._listeners[vid]
            nb_n[i] = len(srcs)
            for jj, src in enumerate(srcs):
                nb_idx[i, jj] = index[src]
                nb_w[i, jj] = agent.neighbour_weights[src]
            extrap[i] = agent.extrapolate_messages
            if agent.max_message_age_s is not None:
                max_age[i] = float(agent.max_message_age_s)
            law_prm.append(agent.params.kernel_array())
        shapers = [self.shapers[vid] for vid in ids]
        return dict(
            order=np.array([index[v] for v in self.order], dtype=np.int64),
            leader=index[self.leader_id],
            offsets=np.array([self.offsets_enu_m[v] for v in ids], dtype=np.float64),
            sh_x=np.zeros((n, 6)), sh_t=np.zeros(n),
            sh_signs=np.zeros((n, shapers[0].obstacles.shape[0])),
            sh_obs=np.ascontiguousarray(np.stack([s.obstacles for s in shapers])),
            sh_prm=np.ascontiguousarray(np.stack([s._prm for s in shapers])),
            sh_side=np.array([s.side_hint_xy for s in shapers], dtype=np.float64),
            nb_idx=nb_idx, nb_w=nb_w, nb_n=nb_n, extrap=extrap, max_age=max_age,
            law_prm=np.ascontiguousarray(np.stack(law_prm)), law_mem=np.zeros((n, 9)),
            law_last_t=np.full(n, np.nan), msgs=np.zeros((n, _MSG_COLS)),
            out=np.full((n, ROW_COLS), np.nan), terms=np.zeros((deg, TERM_COLS)),
            nom=np.zeros(9), nom_in=np.zeros(9), law_out=np.zeros(max(LAW_N_OUT, 19)),
            own_off=np.zeros(9),
            index=index)

    @staticmethod
    def _kernel_args(f: dict, yaw_d_rad: np.ndarray, join: np.ndarray, sep_prm: np.ndarray,
                     sep: np.ndarray) -> tuple:
        return (f["order"], f["leader"], f["offsets"], yaw_d_rad, join, sep_prm, sep,
                f["sh_x"], f["sh_t"], f["sh_signs"], f["sh_obs"], f["sh_prm"], f["sh_side"],
                f["nb_idx"], f["nb_w"], f["nb_n"], f["extrap"], f["max_age"],
                f["law_prm"], f["law_mem"], f["law_last_t"], f["msgs"], f["out"], f["terms"],
                f["nom"], f["law_out"], f["own_off"])

    def _arrays(self) -> dict[str, Any]:
        """Return the arrays of the compiled path, built on first use."""
        if self._fast is None:
            f = self._build_fast()
            f["args"] = self._kernel_args(f, self.yaw_d_rad, self.join, self.sep_prm, self._sep)
            self._fast = f
        return self._fast

    def _load_fast(self) -> None:
        """Objects -> arrays (before the first `step_rows` after `reset` or `step`)."""
        f = self._arrays()
        if len(self._shaper_state) != len(self.vehicle_ids):
            raise RuntimeError("FormationPilot.step_rows before reset()")
        for i, vid in enumerate(self.vehicle_ids):
            st = self._shaper_state[vid]
            f["sh_t"][i] = st.t_s
            f["sh_x"][i, 0:3] = st.delta_pos_enu_m
            f["sh_x"][i, 3:6] = st.delta_vel_enu_m_s
            f["sh_signs"][i] = st.vortex_signs
            agent = self.agents[vid]
            mem = agent.memory
            f["law_mem"][i] = (*mem.integral, *mem.k1_hat, *mem.k2_hat)
            last = agent.last_update_s
            f["law_last_t"][i] = math.nan if last is None else last
            m = self._messages[vid]
            f["msgs"][i] = (m.t_s, *m.pos_enu_m, *m.vel_enu_m_s, *m.acc_enu_m_s2,
                            *m.offset_enu_m, *m.offset_vel, *m.offset_acc)
        self._fast_live = True

    def sync(self) -> None:
        """Copy the compiled path's arrays back into the objects after `step_rows`.

        That makes ``agents``' memories, the shaper states and the last messages current
        (`step` does it by itself).
        """
        if not self._fast_live:
            return
        f = self._arrays()
        for i, vid in enumerate(self.vehicle_ids):
            x = f["sh_x"][i]
            self._shaper_state[vid] = ShaperState(float(f["sh_t"][i]), x[0:3].copy(),
                                                  x[3:6].copy(), f["sh_signs"][i].copy())
            m = f["law_mem"][i].tolist()
            last = float(f["law_last_t"][i])
            self.agents[vid].restore(PositionSmcMemory(tuple(m[0:3]), tuple(m[3:6]),
                                                       tuple(m[6:9])),
                                     None if math.isnan(last) else last)
            r = f["msgs"][i].tolist()
            self._messages[vid] = NeighbourMessage(vid, r[0], tuple(r[1:4]), tuple(r[4:7]),
                                                   tuple(r[7:10]), tuple(r[10:13]),
                                                   tuple(r[13:16]), tuple(r[16:19]))
        self._fast_live = False

    def schedule_arrays(self) -> tuple:
        """Return `schedule_kernel`'s arrays, changed in place, for a compiled caller.

        (parameters, boot yaws, join start offsets, yaw setpoints, join offsets, state).
        """
        return (self.schedule_prm, self._boot_yaw, self._join_from, self.yaw_d_rad, self.join,
                self.schedule_state)

    def step_rows_prepare(self) -> dict[str, Any]:
        """Hand the laws' state to the compiled path's arrays and return them.

        `step_rows` does it by itself; a compiled caller that runs `_pilot_tick_kernel` on
        ``["args"]`` calls it first and `sync` after.
        """
        if not self._fast_live:
            self._load_fast()
        return self._arrays()

    def step_rows(self, t_s: float, rows: np.ndarray) -> np.ndarray:
        """`step` for array callers (the in-process sim): the same laws, compiled, one call.

        ``rows``: (N, >= 6) own telemetry per vehicle in ``vehicle_ids`` order, columns
        pos (3) and vel (3) [ENU] (a `Fleet.states` view works).  Returns an (N, ROW_COLS)
        array in ``vehicle_ids`` order (layout ``ROW_*``), valid until the next call.  Each
        agent still sees only its own row and its graph neighbours' messages; the laws'
        state lives in arrays until `sync` (or `step`) hands it back to the objects.
        """
        if not self._fast_live:
            self._load_fast()
        f = self._arrays()
        self._schedule(t_s, rows[:, 8])
        nominal = f["nom_in"]
        nominal[:] = self.plan.path.sample_tuple(t_s)    # `plan.nominal`'s (p, v, a) in one
        code = _pilot_tick_kernel(float(t_s), rows, nominal, *f["args"])
        if code:
            self._raise_fast(code, t_s)
        return f["out"]

    def _raise_fast(self, code: int, t_s: float) -> None:
        kind, i = divmod(int(code), 1000000)
        vid = self.vehicle_ids[i]
        if kind == _ERR_TIME:
            raise ValueError(f"{vid}: time went backwards (-> {t_s} s)")
        if kind == _ERR_STALE:
            raise StaleMessageError(f"{vid}: a neighbour message is outside the age limit "
                                    f"[0, {self.agents[vid].max_message_age_s}] s", vid)
        raise ValueError(f"{vid}: eq. (4) needs f_z + g > 0 (upward thrust)")
