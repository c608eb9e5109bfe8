"""The per-vehicle path and the single-process path fly the same law: three VehiclePilots fed
the same messages FormationPilot.step passes in memory give bit-identical setpoints (so the
two cannot drift apart; over the wire they differ only by float32 rounding and age)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.distributed.vehicle_pilot import VehiclePilot
from companion.formation.agent import AgentState
from companion.mission.load import load_mission
from companion.pilot import FormationPilot
from companion.plant import fleet_for

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"


@pytest.mark.timeout(300)
def test_vehicle_pilots_reproduce_formation_pilot_step_bit_for_bit():
    mission = load_mission(FIELD160)
    fp = FormationPilot(mission)
    ids, order = fp.vehicle_ids, fp.order
    vps = {vid: VehiclePilot(mission, vid, fp.plan) for vid in ids}
    fleet = fleet_for(mission)
    n_sub = int(round(fleet.physics_rate_hz / mission.control.rate_hz))
    dt = n_sub / fleet.physics_rate_hz

    def states(t):
        r = fleet.estimates
        return {vid: AgentState(t, r[i, 0:3].tolist(), r[i, 3:6].tolist(), r[i, 6:9].tolist())
                for i, vid in enumerate(ids)}

    st = states(0.0)
    fp.reset(0.0, st)
    for vid in ids:
        vps[vid].reset(0.0, st[vid], {v: fp._messages[v] for v in ids if v != vid})
    latest = {v: fp._messages[v] for v in ids}
    compared = 0
    for k in range(800):             # 8 s: take-off, join
        t = k * dt
        st = states(t)
        want = fp.step(t, st)
        for vid in order:            # graph order, as FormationPilot.step runs them
            got = vps[vid].step(t, st[vid], {v: m for v, m in latest.items() if v != vid})
            assert got.mode == "ok"
            assert got.output.command == want[vid].command, (vid, t)
            assert got.output.message == want[vid].message, (vid, t)
            latest[vid] = got.output.message
            compared += 1
        for i, vid in enumerate(ids):
            c = want[vid].command
            fleet.set_setpoint(i, c.thrust_n, np.asarray(c.euler_d_rad))
        fleet.step(n_sub)
    assert compared == 2400
    assert fp.join_started_s is not None and fp.join_started_s < 5.0
