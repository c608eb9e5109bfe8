"""Telemetry of sim_bridge: identity, rates, SET_MESSAGE_INTERVAL, frames, multi-vehicle."""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.frames import enu_to_geodetic

from _sb_client import running_bridge

pytestmark = pytest.mark.timeout(60)

OBSERVED = json.loads((Path(__file__).parents[1] / "fixtures" / "sim_bridge" /
                       "px4_sitl_observed.json").read_text())


def _rates_by_sim_time(msgs) -> dict[str, float]:
    """Messages per simulated second, timed by the ATTITUDE time_boot_ms stamps around them."""
    stamps = [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
    span_s = (stamps[-1] - stamps[0]) / 1000.0
    return {k: n / span_s for k, n in Counter(m.get_type() for m in msgs).items()}


def test_that_the_first_heartbeat_looks_like_px4_sitl_booting_in_hold():
    with running_bridge(speed=2.0, boot_ready_s=3.0) as (bridge, (c,)):
        hb = c.wait_heartbeat()
        ref = OBSERVED["first_heartbeat"]
        assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.mavlink_version) == \
            (ref["type"], ref["autopilot"], ref["base_mode"], ref["custom_mode"],
             ref["mavlink_version"])
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.system_status == mavlink.MAV_STATE_UNINIT
        assert c.wait_ready().system_status == mavlink.MAV_STATE_STANDBY
        st = c.recv("SYS_STATUS")
        ready = OBSERVED["sys_status_ready"]
        assert (st.onboard_control_sensors_present, st.onboard_control_sensors_enabled,
                st.onboard_control_sensors_health) == (
            ready["onboard_control_sensors_present"], ready["onboard_control_sensors_enabled"],
            ready["onboard_control_sensors_health"])


@pytest.mark.parametrize("mode,custom,base", [
    ((4, 3), 0x03040000, 0x1D), ((4, 2), 0x02040000, 0x1D), ((4, 6), 0x06040000, 0x1D),
    ((4, 5), 0x05040000, 0x1D), ((3, 0), 0x00030000, 0x51), ((6, 0), 0x00060000, 0x01)])
def test_that_heartbeat_custom_mode_encodes_px4_main_and_sub_mode(mode, custom, base):
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        assert c.set_mode(*mode) == 0
        hb = c.wait_heartbeat(cond=lambda m: m.custom_mode == custom)
        assert hb.base_mode == base


def test_that_default_stream_rates_match_px4_onboard_mode():
    with running_bridge(speed=2.0) as (bridge, (c,)):
        c.wait_ready()
        rates = _rates_by_sim_time(c.collect(2.5))
        ref = OBSERVED["rates_steady_hz"]
        for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "HIGHRES_IMU",
                     "LOCAL_POSITION_NED", "ALTITUDE", "ATTITUDE_TARGET", "TIMESYNC", "VFR_HUD",
                     "SYS_STATUS", "EXTENDED_SYS_STATE", "GPS_RAW_INT"):
            assert rates.get(name, 0.0) == pytest.approx(ref[name], rel=0.15), name
        assert rates["HEARTBEAT"] == pytest.approx(1.0, abs=0.5)


def test_that_set_message_interval_changes_the_measured_rate():
    with running_bridge(speed=2.0) as (bridge, (c,)):
        att = mavlink.MAVLINK_MSG_ID_ATTITUDE
        lpn = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED

        def measure():
            c.collect(0.2)
            return _rates_by_sim_time(c.collect(1.5))

        assert c.command_result(511, lpn, 5000) == 0       # 200 Hz
        assert measure()["LOCAL_POSITION_NED"] == pytest.approx(200.0, rel=0.1)
        assert c.command_result(511, lpn, -1) == 0
        assert "LOCAL_POSITION_NED" not in measure()
        assert c.command_result(511, lpn, 0) == 0          # back to the default 30 Hz
        assert measure()["LOCAL_POSITION_NED"] == pytest.approx(30.0, rel=0.15)
        assert c.command_result(511, att, 1000) == 0       # above the tick rate: capped there
        assert measure()["ATTITUDE"] == pytest.approx(1.0 / bridge.config.tick_s, rel=0.1)


def test_that_time_boot_ms_runs_in_simulated_time_at_the_speed_factor():
    with running_bridge(speed=5.0) as (bridge, (c,)):
        c.collect(0.3)
        t0_wall, t0_sim, b0 = time.monotonic(), c.sim_time_s(), bridge.t_s
        c.collect(2.0)
        t1_wall, t1_sim, b1 = time.monotonic(), c.sim_time_s(), bridge.t_s
        # the stamps are the plant's simulated time ...
        assert t1_sim - t0_sim == pytest.approx(b1 - b0, abs=0.3)
        # ... which runs at the declared speed at most (a loaded plant lets it stand still
        # rather than burst; its speed is the benchmark's to report, not a timed assert)
        assert 1.0 < (t1_sim - t0_sim) / (t1_wall - t0_wall) <= 5.0 * 1.05
        c.mav.timesync_send(0, 123456789)
        ts = c.recv("TIMESYNC", cond=lambda m: m.ts1 == 123456789)
        assert ts.tc1 / 1e9 == pytest.approx(c.sim_time_s(), abs=0.5)


def test_that_each_vehicle_has_its_own_local_origin_and_a_shared_global_frame():
    starts = ((0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (0.0, -6.0, 0.0))
    with running_bridge(n_vehicles=3, speed=2.0, start_pos_enu_m=starts) as (bridge, clients):
        for i, c in enumerate(clients):
            c.wait_ready()
            lpn = c.recv("LOCAL_POSITION_NED")
            assert lpn.get_srcSystem() == i + 1
            assert math.hypot(lpn.x, lpn.y) < 1e-6 and abs(lpn.z) < 1e-6
            gpi = c.recv("GLOBAL_POSITION_INT")
            cfg = bridge.config
            lat, lon, alt = enu_to_geodetic(starts[i], cfg.home_lat_deg, cfg.home_lon_deg,
                                            cfg.home_alt_amsl_m)
            assert (gpi.lat, gpi.lon) == (round(lat * 1e7), round(lon * 1e7))
            assert gpi.alt == round(alt * 1000) and gpi.relative_alt == 0
            home = c.recv("HOME_POSITION", 5)
            assert (home.latitude, home.longitude) == (gpi.lat, gpi.lon)
            # only its own sysid on its port
            assert {m.get_srcSystem() for m in c.collect(0.2)} == {i + 1}


def test_that_the_gcs_link_carries_every_vehicle_and_its_statustexts():
    from _sb_client import Client, free_port_block
    gcs_port = free_port_block(1)
    gcs = Client(gcs_port)
    try:
        with running_bridge(n_vehicles=2, gcs_remote_port=gcs_port,
                            gcs_local_base_port=0) as (bridge, (c0, c1)):
            c0.wait_ready()
            msgs = gcs.collect(1.5)
            assert {m.get_srcSystem() for m in msgs if m.get_type() == "HEARTBEAT"} == {1, 2}
            rates = _rates_by_sim_time([m for m in msgs if m.get_srcSystem() == 1])
            assert rates["ATTITUDE"] == pytest.approx(15.0, rel=0.2)   # PX4 "normal" mode rate
            c0.collect(0.3)                      # catch up with what queued meanwhile
            # The subject is the GCS link, not the first-try ACK on the offboard link (c0 was
            # not read for 1.5 s of 5x telemetry): command like a GCS, with retries.
            assert c0.command_result_retried(400, 1) == 0
            txt = gcs.recv("STATUSTEXT", cond=lambda m: m.get_srcSystem() == 1)
            assert txt.text == "Armed by external command\t"
    finally:
        gcs.close()


def test_that_a_bridge_can_be_stopped_and_its_ports_reused():
    with running_bridge() as (bridge, (c,)):
        ports = bridge.ports()[0]
    from sim_bridge.bridge import SimBridge
    from sim_bridge.config import BridgeConfig
    again = SimBridge(BridgeConfig(local_base_port=ports["offboard_local"],
                                   remote_base_port=ports["offboard_remote"], gcs_remote_port=None))
    again.start()
    again.stop()
    assert again.error is None
