"""`companion fly`'s per-tick log after the law stops sending: rows go on while PX4 flies.

A safety landing holds the other vehicles in PX4's Hold for ``hold_before_land_s`` before they
land.  The log must keep their telemetry through that wait (phase ``px4_hold``), as it does
through PX4's Land (``px4_land``): a gap of seconds would hide where the held vehicles went.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from companion.fly import _FlyController
from companion.mission import load_mission
from companion.offboard.lifecycle_config import Phase
from companion.plan import build_flight_plan
from companion.recording import TickRecorder

ROOT = Path(__file__).resolve().parents[2]


def _controller():
    mission = load_mission(ROOT / "missions" / "field160.yaml")
    plan = build_flight_plan(mission)
    ids = [v.id for v in mission.vehicles]
    recorder = TickRecorder(ids, ids[0], [], 4.0 * mission.vehicle_model.max_thrust_per_motor_n)
    return _FlyController(mission, plan, recorder), mission


def _states(mission, t_s: float):
    return {v.id: SimpleNamespace(t_s=t_s, pos_enu_m=np.array(v.start_enu_m) + [0.0, 0.0, 2.0],
                                  vel_enu_m_s=np.zeros(3), euler_rad=np.zeros(3))
            for v in mission.vehicles}


def _info(t_s, phases, states):
    return SimpleNamespace(mission_t_s=t_s, phases=phases, states=states)


def test_that_the_log_goes_on_while_the_fleet_waits_in_px4_hold_and_while_it_lands():
    ctrl, mission = _controller()
    ids = [v.id for v in mission.vehicles]
    for k in range(3):                           # the law flies: its own rows
        t = 2.0 + 0.01 * k
        ctrl(t, _states(mission, t))
        ctrl.after_controller(_info(t, {v: Phase.FLYING for v in ids}, _states(mission, t)))
    hold = {ids[0]: Phase.HOLDING, ids[1]: Phase.LANDING, ids[2]: Phase.HOLDING}
    only_hold = {v: Phase.HOLDING for v in ids}
    for k in range(1, 201):                      # 2 s of PX4 Hold, then Land
        t = 2.02 + 0.01 * k
        phases = only_hold if k <= 100 else hold
        ctrl.after_controller(_info(t, phases, _states(mission, t)))
    log = ctrl.recorder.log.to_arrays()
    t_log = np.unique(log["t_s"])
    assert len(t_log) == 203
    assert np.diff(t_log).max() < 0.011          # no gap while PX4 holds
    hold_rows = log["phase"] == "px4_hold"
    assert hold_rows.sum() == 100 * len(ids)
    assert (log["phase"] == "px4_land").sum() == 100 * len(ids)
    assert np.isfinite(log["pos_enu_x_m"][hold_rows]).all()
