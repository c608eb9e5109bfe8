"""Offboard rules of sim_bridge: proof of life, arming, failsafe, frames, thrust model."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from _sb_client import running_bridge

pytestmark = pytest.mark.timeout(60)

OBSERVED = json.loads((Path(__file__).parents[1] / "fixtures" / "sim_bridge" /
                       "px4_sitl_observed.json").read_text())
HOLD, OFFBOARD, RTL, LAND = 0x03040000, 0x00060000, 0x05040000, 0x06040000
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def test_that_offboard_is_accepted_disarmed_without_stream_but_arming_is_refused():
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        assert [a.result for a in c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)] == [0, 0]
        hb = c.wait_heartbeat(cond=lambda m: m.custom_mode == OFFBOARD)
        assert (hb.base_mode, hb.system_status) == (0x01, mavlink.MAV_STATE_UNINIT)   # as observed
        assert c.command_result(ARM, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert c.window_texts()[0].text.startswith("Arming denied")


def test_that_invalid_or_mis_addressed_setpoints_are_not_proof_of_life():
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        c.set_mode(6)
        bad = [dict(q=(math.nan, 0, 0, 0)), dict(q=(0.9, 0, 0, 0)), dict(thrust=1.5),
               dict(thrust=-0.1), dict(thrust=math.nan), dict(type_mask=0x83),
               dict(target=(42, 1)), dict(target=(1, 99))]
        c.start_stream(50.0, **bad[0])
        for sp in bad:
            c.update_stream(**sp)
            c.collect(0.1)
        assert c.command_result(ARM, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        c.stop_stream()
        st = bridge.stats()["sysid1"]
        for reason in ("nan", "quaternion_not_unit", "thrust_out_of_range", "no_attitude_or_rates"):
            assert st.get("setpoint_rejected_" + reason, 0) > 0, reason
        assert st["rx_wrong_target"] > 0
        assert st.get("setpoints_accepted", 0) == 0


def test_that_offboard_arms_with_a_stream_and_climbs_on_thrust_above_hover():
    with running_bridge(speed=4.0) as (bridge, (c,)):
        c.wait_ready()
        c.start_stream(50.0, thrust=0.5)
        c.collect(0.3)
        assert c.set_mode(6) == 0
        hb = c.wait_heartbeat(cond=lambda m: m.custom_mode == OFFBOARD)
        assert (hb.base_mode, hb.system_status) == (0x11, mavlink.MAV_STATE_STANDBY)
        assert c.command_result(ARM, 1) == 0
        assert c.wait_heartbeat(cond=lambda m: m.base_mode & 128).base_mode == 0x91
        c.update_stream(thrust=0.65)
        c.collect(0.1)
        lpn0 = c.recv("LOCAL_POSITION_NED")
        t0 = lpn0.time_boot_ms / 1000
        lpn = c.recv("LOCAL_POSITION_NED", 20, lambda m: m.time_boot_ms / 1000 >= t0 + 3.0)
        # (0.65 / MPC_THR_HOVER - 1) g = 2.9 m/s^2 up, less drag (PX4 SIH: vz -3.4 m/s after 4 s)
        assert lpn.vz - lpn0.vz < -5.0 and lpn.z < lpn0.z - 5.0
        # T = MPC_THR_HOVER -> thrust = m g: the climb rate decays (drag) and does not grow.
        c.update_stream(thrust=0.5)
        t1 = lpn.time_boot_ms / 1000
        lpn2 = c.recv("LOCAL_POSITION_NED", 20, lambda m: m.time_boot_ms / 1000 >= t1 + 6.0)
        assert abs(lpn2.vz) < abs(lpn.vz)
        tgt = c.recv("ATTITUDE_TARGET")
        assert tgt.type_mask == 0 and abs(tgt.thrust - 0.5) < 1e-6
        c.stop_stream()


@pytest.mark.parametrize("name", ["roll+20", "pitch+20"])
def test_that_the_setpoint_quaternion_is_ned_to_frd_like_px4(name):
    ref = OBSERVED["offboard_attitude_commands"][name]
    with running_bridge(speed=4.0) as (bridge, (c,)):
        c.wait_ready()
        c.start_stream(50.0, thrust=0.5)
        c.collect(0.2)
        c.set_mode(6)
        assert c.command_result(ARM, 1) == 0
        c.update_stream(thrust=0.55)
        c.collect(0.5)
        c.update_stream(q=ref["q_sent"], thrust=0.52)
        c.collect(0.6)
        att = c.recv("ATTITUDE")
        exp = ref["ATTITUDE_mean_last1s_deg"]
        assert math.degrees(att.roll) == pytest.approx(exp["roll"], abs=1.5)
        assert math.degrees(att.pitch) == pytest.approx(exp["pitch"], abs=1.5)
        tgt = c.recv("ATTITUDE_TARGET")
        assert list(tgt.q) == pytest.approx(ref["ATTITUDE_TARGET_last_q"], abs=1e-6)
        assert tgt.type_mask == ref["ATTITUDE_TARGET_type_mask"] == 0
        c.stop_stream()


def test_that_rates_only_setpoints_fly_and_show_base_mode_0x81():
    with running_bridge(speed=4.0) as (bridge, (c,)):
        c.wait_ready()
        c.start_stream(50.0, type_mask=0x80, thrust=0.6)
        c.collect(0.2)
        c.set_mode(6)
        assert c.command_result(ARM, 1) == 0
        assert c.wait_heartbeat(cond=lambda m: m.base_mode & 128).base_mode == 0x81
        c.update_stream(type_mask=0x80, thrust=0.6, rates=(0.0, 0.0, 0.5))
        c.collect(1.0)
        yawspeed = [m.yawspeed for m in c.collect(0.3, "ATTITUDE")]
        assert sum(yawspeed) / len(yawspeed) == pytest.approx(0.5, abs=0.1)
        c.stop_stream()


def test_that_stream_loss_triggers_rtl_failsafe_and_disarm_returns_to_offboard():
    with running_bridge(speed=8.0) as (bridge, (c,)):
        c.wait_ready()
        c.start_stream(60.0, thrust=0.5)
        c.collect(0.2)
        c.set_mode(6)
        assert c.command_result(ARM, 1) == 0
        c.update_stream(thrust=0.62)
        c.recv("LOCAL_POSITION_NED", 20, lambda m: m.z < -4.0)
        c.update_stream(thrust=0.5)
        c.collect(0.2)
        # Switching to Offboard while armed needs a fresh stream: fine here.
        c.stop_stream()
        txt = c.recv("STATUSTEXT", cond=lambda m: m.text == "Failsafe activated\t")
        rtl = c.recv("STATUSTEXT", cond=lambda m: m.text.startswith("RTL: start return at"))
        t_fs = c.sim_time_s()
        # Simulated arrival time of the last setpoint, as the vehicle recorded it (final once
        # the failsafe fired).  Reading the client's next ATTITUDE after stop_stream() instead
        # would give an older time by however far the client lags behind 8x telemetry on a
        # loaded machine, and a wall-time stall of the stream thread would shift it the other way.
        t_last = bridge.vehicles[0].commander.last_offboard.t_s
        assert txt.severity == mavlink.MAV_SEVERITY_CRITICAL
        assert 0.8 <= t_fs - t_last <= 1.4                       # COM_OF_LOSS_T = 1 s
        assert rtl.chunk_seq == 0
        hb = c.wait_heartbeat(cond=lambda m: m.custom_mode == RTL)
        assert (hb.base_mode, hb.system_status) == (0x9D, mavlink.MAV_STATE_CRITICAL)
        # While armed, Offboard cannot be re-entered without the stream.
        assert c.set_mode(6) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert c.command_result(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan) == 0
        c.wait_heartbeat(cond=lambda m: m.custom_mode == LAND)
        c.recv("STATUSTEXT", 40, lambda m: m.text == "Disarmed by landing\t")
        hb = c.wait_heartbeat(cond=lambda m: not m.base_mode & 128)
        assert (hb.custom_mode, hb.base_mode, hb.system_status) == \
            (OFFBOARD, 0x11, mavlink.MAV_STATE_UNINIT)


def test_that_offboard_loss_action_follows_com_obl_rc_act():
    with running_bridge(speed=8.0, params={"COM_OBL_RC_ACT": 4}) as (bridge, (c,)):   # Land
        c.wait_ready()
        c.start_stream(60.0, thrust=0.6)
        c.collect(0.2)
        c.set_mode(6)
        assert c.command_result(ARM, 1) == 0
        c.recv("LOCAL_POSITION_NED", 20, lambda m: m.z < -2.0)
        c.stop_stream()
        hb = c.wait_heartbeat(cond=lambda m: m.custom_mode != OFFBOARD)
        assert hb.custom_mode == LAND
