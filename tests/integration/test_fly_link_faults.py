"""Tier 3 (MAVLink): `companion fly --sitl --link-faults` -- field160 through the UDP fault proxy
(sim_bridge.faultproxy) between the companion and the plant process.

A short flight (12 s of mission, then the landing) with 5 % loss and 20 ms jitter each way
completes, lands and disarms; the proxy really dropped datagrams both ways.  The full table of
faults and severities is tools/fault_table.py (docs/reliability.md).  Fails on timeout.
"""

from __future__ import annotations

import pytest
from test_fly_sitl_stalls import FIELD160, _assert_never_disarmed_in_the_air

from companion.mission import load_mission
from companion.offboard.runner import ExitStatus
from companion.options import FlyOptions


def _args(**kw) -> FlyOptions:
    base = dict(sitl=True, sitl_thread=False, lockstep=False, speed=1.0,
                connect=None, setpoint_rate_hz=None, quiet=True, no_plots=True)
    base.update(kw)
    return FlyOptions(**base)


@pytest.mark.timeout(240)
def test_that_a_short_field160_flight_with_5_percent_loss_and_20_ms_jitter_completes(tmp_path):
    from companion.fly import fly_run

    run = fly_run(load_mission(FIELD160), _args(link_faults="loss=5,jitter=20,seed=1"),
                  tmp_path / "out", mission_duration_s=12.0)
    result = run.result
    assert result.status is ExitStatus.COMPLETED, (result.status, result.message)
    assert result.mission_time_s >= 12.0
    _assert_never_disarmed_in_the_air(tmp_path / "out")
    lf = run.summary["link_faults"]
    assert lf["proxy_error"] is None
    for i in range(3):
        for d in ("up", "down"):
            st = lf["proxy"][f"vehicle{i}.{d}"]
            assert st["received"] > 500 and st["lost_random"] > 0.02 * st["received"], (i, d, st)
            # every datagram accounted for: sent, or still delayed when the proxy stopped
            unsent = st["pending"] + st.get(f"{d}_send_error", 0) + st.get("up_no_vehicle_yet", 0)
            assert st["sent"] + unsent == st["received"] - st["lost_random"], st


@pytest.mark.timeout(60)
def test_that_link_faults_need_a_paced_sitl_plant_and_a_valid_spec(tmp_path):
    from companion.fly import SitlBridgeError, fly_run

    mission = load_mission(FIELD160)
    for kw, words in ((dict(lockstep=True), "not --lockstep"),
                      (dict(sitl=False), "needs --sitl"),
                      (dict(), "unknown fault 'lose'"),
                      (dict(), "reboot of vehicle index 3")):
        spec = "reboot=5@3" if "index" in words else ("lose=5" if "lose" in words else "loss=5")
        with pytest.raises(SitlBridgeError, match=words):
            fly_run(mission, _args(link_faults=spec, **kw), tmp_path / "out")
