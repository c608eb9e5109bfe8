"""Real PX4 SIH, one vehicle: the companion's own transport and lifecycle do the protocol.

MavLink (udpin on PX4's offboard port) + VehicleLifecycle on a wall clock, driven tick by tick
at 100 Hz as the fleet runner does: connect, identity and parameter checks, telemetry set-up
(SET_MESSAGE_INTERVAL), wait for position / home / ready to arm, stream SET_ATTITUDE_TARGET,
Offboard, arm, a short climb under our own thrust command (1.5 s), NAV_LAND, PX4's disarm.  PX4's
answers are checked as the companion sees them and, after the link is closed, on the vehicle
(its HEARTBEAT): nothing left armed.
"""

from __future__ import annotations

import math
import time

import pytest

from companion.offboard.lifecycle import LifecycleConfig, Phase, VehicleLifecycle
from companion.transport.clock import WallClock
from companion.transport.link import MavLink
from px4sitl import F450_SIH_PARAMS, Px4Fleet, heartbeat_armed, heartbeat_offboard, home_from_enu

MASS_KG, G = 1.6, 9.8
LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
RATE_HZ = 100.0


@pytest.fixture
def one_px4(px4_build, px4_results):
    lat, lon = home_from_enu(LAT0, LON0, 0.5, 0.5)
    fleet = Px4Fleet(px4_build, [(lat, lon, ALT0)], keep_dir=px4_results / "lifecycle")
    try:
        fleet.start()
        fleet.prepare(F450_SIH_PARAMS)
        yield fleet
    finally:
        problems = fleet.stop()
        assert not problems, problems


@pytest.mark.timeout(240)
def test_that_the_companion_lifecycle_flies_one_real_px4_sih_through_offboard_and_lands(
        one_px4, px4_results):
    inst = one_px4.instances[0]
    assert inst.params_set == pytest.approx(F450_SIH_PARAMS, rel=1e-6)
    clock = WallClock()
    link = MavLink(f"udpin:0.0.0.0:{inst.companion_port}",
                   tlog_path=px4_results / "lifecycle" / "mavlink-0.tlog")
    cfg = LifecycleConfig(mass_kg=MASS_KG, gravity_m_s2=G, setpoint_rate_hz=RATE_HZ,
                          land_timeout_s=60.0)
    lc = VehicleLifecycle("uav1", inst.sysid, 1, link, clock, cfg)
    period = 1.0 / RATE_HZ
    max_up_m = 0.0
    seen_offboard_armed = False
    t_flying = t_land = None
    z0 = 0.0
    with link:
        t_next = clock.now_s()
        t_end = t_next + 150.0
        while not lc.terminal and clock.now_s() < t_end:
            now = clock.now_s()
            link.service(now)
            for msg in link.poll():
                lc.on_message(msg)
            lc.step()
            if lc.ready:
                lc.proceed()
            thrust = euler = None
            if lc.phase is Phase.FLYING:
                if t_flying is None:
                    t_flying = now
                    z0 = lc.status.local_ned_m[2] if lc.status.local_ned_m else 0.0
                dt = now - t_flying
                # 1.5 s at 1.1 m g, then about hover (PX4 SIH F450 hovers at 0.49 = 0.98 m g
                # through MPC_THR_HOVER 0.5), level, holding the current yaw
                thrust = MASS_KG * G * (1.1 if dt < 1.5 else 0.98)
                euler = (0.0, 0.0, lc.status.yaw_enu_rad)
                if dt > 3.5 and t_land is None:
                    t_land = now
                    lc.request_land("test: land")
            lc.stream(thrust, euler)
            st = lc.status
            if t_flying is not None and st.local_ned_m is not None:
                max_up_m = max(max_up_m, z0 - st.local_ned_m[2])
            if st.armed and lc.in_offboard:
                seen_offboard_armed = True
            t_next += period
            clock.sleep_until(t_next)
        lc.restore_streams()
        for _ in range(5):                      # let the interval-0 commands go out
            link.poll()
            time.sleep(0.02)
    phases = [p for _, p in lc.history]
    report = (f"phases {[p.name for p in phases]}, failure {lc.failure!r}, warnings "
              f"{lc.warnings}, params {lc.params}, streams {lc.stream_results}, "
              f"statustexts {[t.text for t in lc.status.statustexts]}")
    assert lc.failure is None, report
    assert phases == [Phase.CONNECTING, Phase.CHECKING, Phase.WAIT_POSITION, Phase.STREAMING,
                      Phase.OFFBOARD_REQUESTED, Phase.ARMING, Phase.FLYING, Phase.LANDING,
                      Phase.LANDED], report
    # CHECKING: PX4's parameters, INT32 decoded byte-wise
    assert lc.params["MPC_THR_HOVER"] == pytest.approx(0.5)
    assert lc.params["COM_OF_LOSS_T"] == pytest.approx(1.0)
    assert lc.params["NAV_RCL_ACT"] == 2 and isinstance(lc.params["NAV_RCL_ACT"], int)
    assert lc.params["COM_OBL_RC_ACT"] == 0
    assert lc.hover_thrust == pytest.approx(0.5)
    # telemetry set-up accepted by PX4 for the streams the companion reads
    for mid in (31, 32, 33, 245, 1, 242):
        assert lc.stream_results.get(mid) == "accepted", report
    assert seen_offboard_armed, report
    assert max_up_m > 0.5, f"climbed only {max_up_m:.2f} m; {report}"
    assert not lc.status.armed
    # the vehicle itself, with the companion's link closed
    hb = one_px4.observe(2.5)[0]
    assert hb is not None, "PX4 sent no HEARTBEAT after the flight"
    assert not heartbeat_armed(hb), (hb.base_mode, hex(hb.custom_mode))
    print(f"\nPX4 ready to arm {inst.t_ready_s:.1f} s after start; climbed {max_up_m:.2f} m; "
          f"after landing: base_mode {hb.base_mode:#x}, custom_mode {hb.custom_mode:#010x} "
          f"(offboard {heartbeat_offboard(hb)}), system_status {hb.system_status}; "
          f"{lc.setpoints_sent} setpoints; phases "
          + ", ".join(f"{p.name}@{t:.1f}" for t, p in lc.history))
    assert math.isfinite(max_up_m)
