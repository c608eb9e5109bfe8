"""COMMAND_LONG / COMMAND_INT answers of sim_bridge against what PX4 SITL answered."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from _sb_client import NAN, running_bridge

pytestmark = pytest.mark.timeout(60)

OBSERVED = json.loads((Path(__file__).parents[1] / "fixtures" / "sim_bridge" /
                       "px4_sitl_observed.json").read_text())
HOLD = 0x03040000
ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = 0x02040000
LAND = 0x06040000
RTL = 0x05040000
OFFBOARD = 0x00060000


def observed(label):
    return next(c for c in OBSERVED["commands"] if c["label"] == label)


def test_that_arming_before_preflight_ready_is_rejected_with_the_two_chunk_statustext():
    with running_bridge(boot_ready_s=60.0, speed=1.0) as (bridge, (c,)):
        acks = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        texts = c.window_texts() + c.collect(0.3, "STATUSTEXT")
        assert [a.result for a in acks] == observed("arm_again_+1.5s")["results"] == [1]
        assert [(t.severity, t.text, t.chunk_seq) for t in texts] == \
            [(s["severity"], s["text"], s["chunk_seq"])
             for s in observed("arm_again_+1.5s")["statustexts"]]
        assert texts[0].id == texts[1].id
        assert acks[0].target_system == 255 and acks[0].target_component == 190


def test_that_arm_and_disarm_are_accepted_in_hold_once_ready():
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result(ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        hb = c.wait_heartbeat(cond=lambda m: m.base_mode & 128)
        assert (hb.base_mode, hb.custom_mode, hb.system_status) == \
            (0x9D, HOLD, mavlink.MAV_STATE_ACTIVE)
        assert c.command_result(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0   # already armed
        assert c.command_result(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
        hb = c.wait_heartbeat(cond=lambda m: not m.base_mode & 128)
        assert (hb.base_mode, hb.custom_mode, hb.system_status) == \
            (0x1D, HOLD, mavlink.MAV_STATE_STANDBY)


def test_that_do_set_mode_is_acked_twice_and_unknown_commands_are_unsupported():
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        acks = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        assert [a.result for a in acks] == \
            observed("do_set_mode_hold(AUTO.LOITER)")["results"] == [0, 0]
        assert [a.result for a in c.command(31000)] == \
            observed("unknown_command_31000")["results"] == [3]
        assert c.command_result(ARM_DISARM, 3) == mavlink.MAV_RESULT_UNSUPPORTED
        # unknown main mode / AUTO.MISSION (no mission) / no custom flag -> rejected
        assert c.set_mode(42) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert c.set_mode(4, 4) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert c.command_result(mavlink.MAV_CMD_DO_SET_MODE, 0, 4, 3) == 1


def test_that_set_mode_message_is_acked_as_do_set_mode():
    with running_bridge() as (bridge, (c,)):
        c.mav.set_mode_send(1, 1, TAKEOFF)
        ack = c.recv("COMMAND_ACK")
        assert (ack.command, ack.result) == (mavlink.MAV_CMD_DO_SET_MODE, 0)
        assert c.wait_heartbeat(cond=lambda m: m.custom_mode == TAKEOFF).base_mode == 0x1D


def test_that_message_interval_and_request_message_results_match_px4():
    with running_bridge() as (bridge, (c,)):
        att = mavlink.MAVLINK_MSG_ID_ATTITUDE
        cases = [("set_message_interval_ATTITUDE_200Hz(5000us)", (511, att, 5000)),
                 ("set_message_interval_unknown_msg_12345", (511, 12345, 100000)),
                 ("request_message_12345(nonexistent)", (512, 12345)),
                 ("request_message_70(RC_CHANNELS_OVERRIDE)", (512, 70)),
                 ("request_message_242(HOME_POSITION)", (512, 242))]
        for label, (cmd, *p) in cases:
            assert [a.result for a in c.command(cmd, *p)] == observed(label)["results"], label
        assert c.command_result(511, 0, 100000) == mavlink.MAV_RESULT_FAILED        # HEARTBEAT
        assert c.command_result(511, att, 10000, 1) == mavlink.MAV_RESULT_FAILED    # p3 != 0
        assert c.command_result(511, att, 0) == 0
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, att, 0, 0, 0, 0,
                                0, 0)
        mi = c.recv("MESSAGE_INTERVAL")
        reply = OBSERVED["message_interval"]["MESSAGE_INTERVAL_reply"]
        assert (mi.message_id, mi.interval_us) == (30, reply["interval_us"])


def test_that_autopilot_version_is_sent_before_the_ack():
    with running_bridge() as (bridge, (c,)):
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        first = c.recv(["AUTOPILOT_VERSION", "COMMAND_ACK"])
        assert first.get_type() == "AUTOPILOT_VERSION"
        assert first.capabilities == 0xE8FF
        ack = c.recv("COMMAND_ACK")
        assert (ack.command, ack.result) == (512, 0)
        # legacy REQUEST_AUTOPILOT_CAPABILITIES (MAVSDK alternates with it)
        c.mav.command_long_send(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0)
        assert c.recv(["AUTOPILOT_VERSION", "COMMAND_ACK"]).get_type() == "AUTOPILOT_VERSION"


def test_that_wrong_targets_get_no_ack_and_no_effect_while_broadcast_is_honoured():
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        assert c.command(512, 148, target=(42, 1), timeout_s=0.5) == []
        assert c.command(512, 148, target=(1, 99), timeout_s=0.5) == []
        assert c.command(400, 1, target=(42, 1), timeout_s=0.5) == []
        assert not c.wait_heartbeat().base_mode & 128
        assert [a.result for a in c.command(512, 148, target=(0, 0))] == \
            observed("request_message_148_target_sys_0(broadcast)")["results"]
        assert bridge.stats()["sysid1"]["rx_wrong_target"] == 3


def test_that_takeoff_while_disarmed_switches_mode_and_stays_disarmed():
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        ref = observed("nav_takeoff_nan_disarmed")
        assert [a.result for a in c.command(22, *[NAN] * 7)] == ref["results"]
        hb = c.wait_heartbeat(cond=lambda m: m.custom_mode == TAKEOFF)
        assert hb.custom_mode == ref["custom_mode_after"] and not hb.base_mode & 128


def test_that_disarm_in_air_is_denied_unless_forced_and_termination_needs_arming():
    with running_bridge(speed=8.0) as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == \
            mavlink.MAV_RESULT_DENIED
        assert c.command_result(400, 1) == 0
        assert c.command_result(22, *[NAN] * 7) == 0
        c.recv("LOCAL_POSITION_NED", cond=lambda m: m.z < -1.0)
        assert c.command_result(400, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert c.command_result(400, 0, 21196) == 0
        assert not c.wait_heartbeat().base_mode & 128


def test_that_takeoff_climbs_to_mis_takeoff_alt_then_land_disarms_after_com_disarm_land():
    with running_bridge(speed=10.0) as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result(400, 1) == 0
        assert c.command_result(22, *[NAN] * 7, use_int=True) == 0
        assert "Using default takeoff altitude: 2.5 m\t" in [m.text for m in c.window_texts()]
        c.wait_heartbeat(cond=lambda m: m.custom_mode == HOLD)       # takeoff done -> Hold
        gpi = c.recv("GLOBAL_POSITION_INT", 20, lambda m: abs(m.relative_alt - 2500) < 100)
        t_hover = gpi.time_boot_ms / 1000
        c.wait_sim_time(t_hover + 2.0)
        assert abs(c.recv("GLOBAL_POSITION_INT").relative_alt - 2500) < 150
        acks = c.command(21, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert [a.result for a in acks] == [0]
        assert c.wait_heartbeat(cond=lambda m: m.custom_mode == LAND).base_mode == 0x9D
        landed = c.recv("STATUSTEXT", 20, lambda m: m.text == "Landing detected\t")
        t_landed = c.sim_time_s()
        c.recv("STATUSTEXT", 20, lambda m: m.text == "Disarmed by landing\t")
        t_disarm = c.sim_time_s()
        assert 1.8 <= t_disarm - t_landed <= 2.4      # COM_DISARM_LAND = 2 s
        hb = c.wait_heartbeat(cond=lambda m: not m.base_mode & 128)
        assert (hb.base_mode, hb.custom_mode) == (0x1D, HOLD)           # back to Hold
        assert landed is not None


def test_that_an_armed_vehicle_that_never_takes_off_disarms_after_com_disarm_prflt():
    with running_bridge(speed=10.0) as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result(400, 1) == 0
        t_arm = c.ack_sim_time_s
        c.recv("STATUSTEXT", 20, lambda m: m.text.startswith("Disarmed by auto preflight"))
        # COM_SPOOLUP_TIME (1 s) + COM_DISARM_PRFLT (10 s)
        assert 10.8 <= c.sim_time_s() - t_arm <= 11.4


def test_that_takeoff_also_flies_with_the_px4_style_pid_inner_loop():
    with running_bridge(speed=10.0, inner_loop="px4_pid") as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result(400, 1) == 0
        assert c.command_result(22, *[NAN] * 7) == 0
        c.recv("GLOBAL_POSITION_INT", 20, lambda m: abs(m.relative_alt - 2500) < 100)
        att = c.recv("ATTITUDE")
        assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05


def test_that_do_set_actuator_is_accepted_and_recorded_and_do_set_servo_is_unsupported():
    """PX4's Commander ACCEPTs DO_SET_ACTUATOR unconditionally (its values go to the outputs of
    "Peripheral via Actuator Set 1..6", NaN = unchanged) and knows no DO_SET_SERVO command."""
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result_retried(mavlink.MAV_CMD_DO_SET_ACTUATOR, NAN, 0.75, NAN, NAN,
                                        NAN, NAN, 0) == mavlink.MAV_RESULT_ACCEPTED
        assert c.command_result_retried(mavlink.MAV_CMD_DO_SET_ACTUATOR, 1.0, NAN, NAN, NAN,
                                        NAN, NAN, 0) == mavlink.MAV_RESULT_ACCEPTED
        assert c.command_result_retried(mavlink.MAV_CMD_DO_SET_SERVO, 9, 1900) == \
            mavlink.MAV_RESULT_UNSUPPORTED
        payload = bridge.vehicles[0].payload
        assert payload.value(1) == 1.0 and payload.value(2) == 0.75   # NaN kept set 2's value
        recs = bridge.payload_records()["sysid1"]
        assert [(r["command"], r["result"]) for r in recs][-3:] == [(187, 0), (187, 0), (183, 3)]
        assert recs[-2]["params"][:2] == [1.0, None] and not recs[-2]["armed"]
        assert recs[-2]["t_s"] >= recs[-3]["t_s"] > 0.0
