"""FormationAgent: distributed interface (own state + neighbours only) and 3-agent consensus."""

import math

import numpy as np
import pytest

from companion.formation.agent import (
    AgentReference,
    AgentState,
    FormationAgent,
    MissingNeighbourMessageError,
    NeighbourMessage,
    NonNeighbourMessageError,
    StaleMessageError,
)
from companion.formation.graph import FormationGraph
from companion.formation.position import PositionSmcParams

Z3 = (0.0, 0.0, 0.0)
GRAPH = FormationGraph.from_receive_map("uav1", {"uav2": {"uav1": 1.0}, "uav3": {"uav2": 1.0}})
OFFSETS = {"uav1": Z3, "uav2": (0.0, -1.0, 0.0), "uav3": (0.0, 1.0, 0.0)}
START = {"uav1": (0.5, 0.5, 0.01), "uav2": (-1.0, -2.0, 0.01), "uav3": (-1.0, 2.0, 0.01)}
PARAMS = PositionSmcParams(drag_n_s_m=(0.3, 0.3, 0.45))


def _agents(**kw):
    return {v: FormationAgent.from_graph(GRAPH, v, OFFSETS[v], PARAMS, **kw)
            for v in GRAPH.vehicle_ids}


def _hover_ref(pos=(0.0, 0.0, 2.0), yaw=0.4):
    return AgentReference(pos, Z3, Z3, Z3, Z3, Z3, yaw)


def _msg(vid, t=0.0, pos=Z3):
    return NeighbourMessage(vid, t, pos, Z3, Z3, Z3, Z3, Z3)


def test_that_an_agent_rejects_a_message_from_a_vehicle_that_is_not_its_neighbour():
    a = _agents()
    st = AgentState(0.0, (0.0, 1.0, 2.0), Z3, Z3)
    with pytest.raises(NonNeighbourMessageError, match="uav3: got a message from 'uav1'"):
        a["uav3"].update(0.0, st, _hover_ref(), {"uav2": _msg("uav2"), "uav1": _msg("uav1")})
    with pytest.raises(NonNeighbourMessageError, match="uav1: got a message from 'uav2'"):
        a["uav1"].update(0.0, st, _hover_ref(), {"uav2": _msg("uav2")})
    with pytest.raises(NonNeighbourMessageError, match="sent by 'uav1'"):
        a["uav3"].update(0.0, st, _hover_ref(), {"uav2": _msg("uav1")})


def test_that_an_agent_refuses_to_run_without_its_neighbours_message():
    a = _agents()
    with pytest.raises(MissingNeighbourMessageError, match=r"uav3: no message from .*uav2"):
        a["uav3"].update(0.0, AgentState(0.0, Z3, Z3, Z3), _hover_ref(), {})


def test_that_a_stale_message_is_rejected_when_an_age_limit_is_set():
    agent = FormationAgent.from_graph(GRAPH, "uav2", OFFSETS["uav2"], PARAMS,
                                      max_message_age_s=0.05)
    with pytest.raises(StaleMessageError, match="uav2: message from 'uav1' has age 0.1"):
        agent.update(1.0, AgentState(1.0, Z3, Z3, Z3), _hover_ref(), {"uav1": _msg("uav1", 0.9)})


def test_that_the_agent_only_holds_its_own_row_of_the_graph():
    a = _agents()
    assert dict(a["uav3"].neighbour_weights) == {"uav2": 1.0}
    assert dict(a["uav1"].neighbour_weights) == {} and a["uav1"].is_leader
    with pytest.raises(ValueError, match="leader's nominal offset must be 0"):
        FormationAgent.from_graph(GRAPH, "uav1", (1.0, 0.0, 0.0), PARAMS)


def test_that_hovering_on_the_reference_commands_weight_and_level_attitude():
    a = _agents()
    ref = _hover_ref()
    st = AgentState(0.0, np.array([0.0, 0.0, 2.0]), np.zeros(3), np.array([0.0, 0.0, 0.4]))
    cmd, msg = a["uav1"].update(0.0, st, ref, {})
    cmd, msg = a["uav1"].update(0.01, st, ref, {})
    assert cmd.thrust_n == pytest.approx(1.6 * 9.8, abs=1e-12)
    assert cmd.euler_d_rad == (0.0, 0.0, 0.4)
    assert cmd.formation_error_enu_m == Z3 and not cmd.saturated
    assert msg.acc_enu_m_s2 == Z3 and msg.pos_enu_m == (0.0, 0.0, 2.0)
    # a follower sitting in its slot next to the hovering leader also hovers
    st2 = AgentState(0.0, (0.0, -1.0, 2.0), Z3, Z3)
    cmd2, msg2 = a["uav2"].update(0.01, st2, _hover_ref((0.0, -1.0, 2.0)), {"uav1": msg})
    assert cmd2.thrust_n == pytest.approx(1.6 * 9.8, abs=1e-12)
    assert cmd2.euler_d_rad[:2] == (0.0, 0.0) and msg2.offset_enu_m == (0.0, -1.0, 0.0)


def _nominal_path(t):
    """Leader's nominal path P(t): climb to 2 m, then a 0.5 m/s straight line in x."""
    return (0.5 * t, 0.0, 2.0), (0.5, 0.0, 0.0), Z3


def _deflection(vid, t):
    """APF-like deflections: the leader sidesteps in y, uav3 dips in z, uav2 none."""
    if vid == "uav1":
        return (0.0, 0.3 * math.sin(0.4 * t), 0.0), (0.0, 0.12 * math.cos(0.4 * t), 0.0), \
            (0.0, -0.048 * math.sin(0.4 * t), 0.0)
    if vid == "uav3":
        return (0.0, 0.0, 0.2 * math.sin(0.5 * t)), (0.0, 0.0, 0.1 * math.cos(0.5 * t)), \
            (0.0, 0.0, -0.05 * math.sin(0.5 * t))
    return Z3, Z3, Z3


def _reference(vid, t):
    p, v, a = _nominal_path(t)
    d, dv, da = _deflection(vid, t)
    o = OFFSETS[vid]
    r = tuple(p[k] + o[k] + d[k] for k in range(3))
    return AgentReference(r, tuple(v[k] + dv[k] for k in range(3)),
                          tuple(a[k] + da[k] for k in range(3)), d, dv, da, 0.0)


def test_that_three_double_integrator_agents_reach_consensus_with_time_varying_offsets():
    """Field160 graph, paper start positions, 100 Hz control, messages one tick old."""
    agents = _agents()
    kd = PARAMS._drag_over_m
    x = {v: list(START[v]) for v in agents}
    vel = {v: [0.0, 0.0, 0.0] for v in agents}
    dt, sub = 0.01, 4
    inbox = {v: agents[v].initial_message(0.0, AgentState(0.0, START[v], Z3, Z3),
                                          _reference(v, 0.0))
             for v in agents}
    t = 0.0
    for _ in range(int(25.0 / dt)):
        outbox, f = {}, {}
        for v, agent in agents.items():
            st = AgentState(t, tuple(x[v]), tuple(vel[v]), Z3)
            msgs = {src: inbox[src] for src in agent.neighbour_weights}
            cmd, outbox[v] = agent.update(t, st, _reference(v, t), msgs)
            f[v] = cmd.acc_cmd_enu_m_s2
            last = cmd
            if v != "uav1" and t > 20.0:  # the formation error (11) has converged
                assert max(abs(c) for c in cmd.formation_error_enu_m) < 1e-3, (v, t, cmd)
        inbox = outbox
        h = dt / sub
        for _ in range(sub):
            for v in agents:
                for k in range(3):
                    vel[v][k] += h * (f[v][k] - kd[k] * vel[v][k])
                    x[v][k] += h * vel[v][k]
        t += dt
    assert last.t_s == pytest.approx(25.0 - dt)
    # each vehicle is in its slot: P(t) + delta_i + Delta_i (followers do not copy Delta_0)
    for v in agents:
        r = _reference(v, t)[0]
        np.testing.assert_allclose(x[v], r, atol=1e-3, err_msg=v)  # no v*dt lag
