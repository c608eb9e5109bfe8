"""The fleet's plan hold on a silent vehicle (PeerController._plan_hold, docs/deployment.md
section 8): who holds on what, when the plan is released, when a hold becomes a landing.
Pure logic: the peer link is a stand-in that records "land all" and holds a progress."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from companion.distributed.peer_controller import PeerController
from companion.formation.agent import NeighbourMessage
from companion.mission import load_mission
from companion.plan import build_flight_plan
from companion.recording import TickRecorder
from companion.transport.neighbour_exchange import PlanProgress

Z = (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def mission():
    return load_mission("missions/field160.yaml")


def _ctl(mission, vid):
    plan = build_flight_plan(mission)
    ids = [v.id for v in mission.vehicles]
    peers = SimpleNamespace(receiver=SimpleNamespace(progress=None, land_all_from=None),
                            land_alls=0)
    peers.land_all = lambda: setattr(peers, "land_alls", peers.land_alls + 1)
    ctl = PeerController(mission, vid, plan, peers, TickRecorder(ids, "uav1", [], 32.0),
                         lambda: 0.0, land_after_s=2.0)
    return ctl, peers


def _heard(t, **ages):
    return {v: NeighbourMessage(v, t - age, Z, Z, Z, Z, Z, Z) for v, age in ages.items()}


def _tick(ctl, t, heard):
    ctl._plan_hold(t, t, heard)
    ctl.plan_t_s = ctl.plan_clock.advance(t)[0]


T = 30.0        # field160: mid-coverage


def test_that_the_leader_holds_on_a_silent_vehicle_releases_when_it_is_back(mission):
    ctl, peers = _ctl(mission, "uav1")
    _tick(ctl, T, _heard(T, uav2=0.0, uav3=0.02))
    assert not ctl.plan_clock.holding
    _tick(ctl, T + 0.01, _heard(T + 0.01, uav2=0.3, uav3=0.02))     # older than 0.25 s
    assert ctl.plan_clock.holding
    assert ctl.events[-1]["event"] == "plan_hold"
    assert ctl.events[-1]["why"] == "vehicle(s) ['uav2'] silent"
    _tick(ctl, T + 1.0, _heard(T + 1.0, uav2=0.0, uav3=0.0))
    assert not ctl.plan_clock.holding and ctl.events[-1]["event"] == "plan_release"
    assert ctl.land_request() is None and peers.land_alls == 0


def test_that_a_hold_of_land_after_s_lands_the_leader_and_sends_land_all(mission):
    ctl, peers = _ctl(mission, "uav1")
    t = T
    while t < T + 1.99:
        _tick(ctl, t, _heard(t, uav2=t - T + 0.3, uav3=0.0))   # uav2 silent from T
        t += 0.01
    assert ctl.plan_clock.holding and ctl.land_request() is None
    _tick(ctl, T + 2.0, _heard(T + 2.0, uav2=2.3, uav3=0.0))
    assert "plan held 2 s (vehicle(s) ['uav2'] silent): landing" in ctl.land_request()
    assert peers.land_alls == 3
    # the plan stood still: braked over 1 s (0.5 s of plan), then no progress
    assert ctl.plan_t_s == pytest.approx(T + 0.5, abs=0.02)


def test_that_no_hold_starts_in_the_final_descent(mission):
    ctl, _ = _ctl(mission, "uav1")
    t = ctl.plan.landing_start_s + 0.5
    _tick(ctl, t, _heard(t, uav2=0.0, uav3=0.0))
    _tick(ctl, t + 0.01, _heard(t + 0.01, uav2=5.0, uav3=5.0))
    assert not ctl.plan_clock.holding


def test_that_a_follower_holds_on_the_leaders_hold_and_resyncs_on_its_release(mission):
    ctl, _ = _ctl(mission, "uav2")
    fresh = dict(uav1=0.0, uav3=0.0)
    ctl.peers.receiver.progress = PlanProgress(T, T, "coverage")
    _tick(ctl, T, _heard(T, **fresh))
    assert not ctl.plan_clock.holding
    ctl.peers.receiver.progress = PlanProgress(T + 0.02, T + 0.02, "hold")
    _tick(ctl, T + 0.03, _heard(T + 0.03, **fresh))
    assert ctl.plan_clock.holding
    assert ctl.events[-1]["why"] == "the leader uav1 holds the plan"
    ctl.peers.receiver.progress = PlanProgress(T + 3.0, T + 0.5, "coverage")
    _tick(ctl, T + 3.0, _heard(T + 3.0, **fresh))
    assert not ctl.plan_clock.holding and ctl._resync


def test_that_a_follower_holds_on_a_silent_leader_only_while_it_hears_someone_else(mission):
    ctl, _ = _ctl(mission, "uav2")
    ctl.peers.receiver.progress = PlanProgress(T, T, "coverage")
    _tick(ctl, T, _heard(T, uav1=0.0, uav3=0.0))
    # everybody silent: most likely this companion's own link; no plan hold (hold slot only)
    _tick(ctl, T + 0.5, _heard(T + 0.5, uav1=0.5, uav3=0.5))
    assert not ctl.plan_clock.holding
    # only the leader silent: the leader is down; hold
    _tick(ctl, T + 0.6, _heard(T + 0.6, uav1=0.6, uav3=0.0))
    assert ctl.plan_clock.holding
    assert ctl.events[-1]["why"] == "the leader uav1 is silent"
