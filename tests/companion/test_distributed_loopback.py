"""One VehiclePilot per vehicle over real MAVLink bytes on loopback UDP (in-process plant):
the nominal flight, uav3's neighbour link dropped 2 s, uav2's companion killed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.distributed.loopback_flight import flight_metrics, fly_loopback
from companion.distributed.vehicle_pilot import VehiclePilot
from companion.formation.agent import AgentState
from companion.mission.load import load_mission
from companion.report.metrics import align_fleet

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"
DURATION_S = 12.0            # take-off, join (ends ~7 s), climb to the first lane
MIN_SEP_M = 0.7              # the field160 test's separation limit


@pytest.fixture(scope="module")
def mission():
    return load_mission(FIELD160)


def _slot_error(mission, result, vid):
    """|pos_vid - pos_leader - offset_vid| per tick (horizontal) [m], and the times."""
    ids = tuple(v.id for v in mission.vehicles)
    al = align_fleet(result.log.to_arrays(), ids)
    off = {o.vehicle_id: np.asarray(o.offset_enu_m) for o in mission.formation.offsets}
    k, lead = ids.index(vid), ids.index("uav1")
    d = al.pos_enu_m[:, k, :2] - al.pos_enu_m[:, lead, :2] - off[vid][:2]
    return al.t_s, np.linalg.norm(d, axis=1)


@pytest.fixture(scope="module")
def nominal(mission):
    return fly_loopback(mission, duration_s=DURATION_S)


@pytest.mark.timeout(300)
def test_three_companions_over_udp_fly_in_formation(mission, nominal):
    m = flight_metrics(mission, nominal)
    assert nominal.hold_started_s == {}, nominal.hold_started_s
    assert nominal.datagrams > 0 and nominal.decode_errors == []
    for vid in m.follower_ids:
        for ax, stats in m.formation[vid].items():
            assert stats.rms_m < 0.10, (vid, ax, stats)
    assert m.min_separation_m >= MIN_SEP_M
    t, e = _slot_error(mission, nominal, "uav3")
    assert np.max(e[t > 8.0]) < 0.3      # after the join, uav3 is in its slot


@pytest.mark.timeout(300)
def test_uav3_link_dropped_2s_holds_slot_and_recovers(mission, nominal):
    r = fly_loopback(mission, duration_s=DURATION_S, drop={"uav3": (8.0, 10.0)})
    # uav3 noticed within the age limit, held, and went back to consensus after the restore
    assert 8.0 < r.hold_started_s["uav3"] <= 8.0 + 0.25 + 0.03
    assert 10.0 <= r.hold_ended_s["uav3"] < 10.1
    assert "uav3" not in r.land_requested_s
    assert set(r.hold_started_s) == {"uav3"}
    m = flight_metrics(mission, r)
    assert m.min_separation_m >= MIN_SEP_M
    t, e = _slot_error(mission, r, "uav3")
    # hold-slot kept it near its slot; the error peaks (0.52 m) just after the restore
    assert np.max(e[t > 8.0]) < 0.6
    t0, e0 = _slot_error(mission, nominal, "uav3")
    assert e[-1] < 0.1 and e[-1] < e0[-1] + 0.05           # formation recovered by 12 s


@pytest.mark.timeout(300)
def test_uav2_companion_killed_uav3_holds_then_lands_nobody_collides(mission):
    r = fly_loopback(mission, duration_s=DURATION_S, kill={"uav2": 7.0}, land_after_s=2.0)
    assert 7.0 < r.hold_started_s["uav3"] <= 7.0 + 0.25 + 0.03
    assert r.land_requested_s["uav3"] == pytest.approx(r.hold_started_s["uav3"] + 2.0,
                                                       abs=0.011)
    assert "uav1" not in r.hold_started_s         # the leader listens to nobody
    m = flight_metrics(mission, r)
    assert m.min_separation_m >= MIN_SEP_M
    ids = tuple(v.id for v in mission.vehicles)
    al = align_fleet(r.log.to_arrays(), ids)
    z = al.pos_enu_m[:, :, 2]
    k3 = ids.index("uav3")
    assert z[-1, k3] < z[al.t_s > 9.5][0, k3] - 0.8        # uav3 is descending (Land)
    assert np.all(np.diff(z[al.t_s > 10.0, k3]) < 0.0)


def test_vehicle_pilot_needs_every_vehicle_heard_before_it_starts(mission):
    p = VehiclePilot(mission, "uav3")
    own = AgentState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"uav3: cannot start without a message of \['uav1', "
                                         r"'uav2'\]"):
        p.reset(0.0, own, {})
    with pytest.raises(ValueError, match="uav9"):
        VehiclePilot(mission, "uav9")
    with pytest.raises(RuntimeError, match="before reset"):
        p.step(0.0, own, {})
