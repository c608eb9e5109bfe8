"""Crashes / defects found by the fuzz tests, pinned as plain regression tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_companion_rx_fuzz import COMPID, SYSID, Harness

from _mav_strategies import encode


def test_param_value_with_unsupported_type_is_ignored():
    # found: ValueError "unsupported MAV_PARAM_TYPE 0" raised out of VehicleLifecycle.on_message
    h = Harness()
    h.feed(b'\xfd\x15\x00\x00\x00\x01\x01\x16\x00\x00\x00\x00\xc0\x7f\x00\x00\x00\x00'
           b'MPC_THR_HOVERU\xeb')
    assert "MPC_THR_HOVER" not in h.lc.params


def test_param_value_nan_is_ignored():
    # a NaN COM_OBL_RC_ACT would reach int() in CHECKING (ValueError)
    h = Harness()
    h.feed(encode(mavlink.MAVLink_param_value_message,
                  dict(param_id=b"COM_OBL_RC_ACT", param_value=math.nan, param_type=9,
                       param_count=1, param_index=0), SYSID, COMPID))
    assert "COM_OBL_RC_ACT" not in h.lc.params


def test_attitude_quaternion_with_nan_rates_is_dropped():
    # found: q valid but rollspeed/pitchspeed/yawspeed NaN -> NaN body rates in the estimate
    h = Harness()
    h.feed(encode(mavlink.MAVLink_local_position_ned_message,
                  dict(time_boot_ms=0, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0),
                  SYSID, COMPID))
    h.feed(encode(mavlink.MAVLink_attitude_quaternion_message,
                  dict(time_boot_ms=0, q1=1.0, q2=0.0, q3=0.0, q4=0.0, rollspeed=math.nan,
                       pitchspeed=math.nan, yawspeed=math.nan, repr_offset_q=[0.0] * 4),
                  SYSID, COMPID))
    assert not h.est.has_data
    h.feed(encode(mavlink.MAVLink_attitude_quaternion_message,
                  dict(time_boot_ms=0, q1=1.0, q2=0.0, q3=0.0, q4=0.0, rollspeed=0.1,
                       pitchspeed=0.0, yawspeed=0.0, repr_offset_q=[0.0] * 4), SYSID, COMPID))
    assert h.est.has_data and np.all(np.isfinite(h.est._rates_frd))


def test_sim_bridge_setpoint_after_mpc_thr_hover_zero():
    # found: PARAM_SET MPC_THR_HOVER = 0, then SET_ATTITUDE_TARGET -> ZeroDivisionError in
    # decode_set_attitude_target (vehicle.handle); negative values gave a negative force
    from test_sim_bridge_rx_fuzz import _SETPOINT, GCS
    from test_sim_bridge_rx_fuzz import Harness as BridgeHarness
    for hover in (0.0, -0.5):
        h = BridgeHarness()
        h.feed(encode(mavlink.MAVLink_param_set_message,
                      dict(target_system=1, target_component=1, param_id=b"MPC_THR_HOVER",
                           param_value=hover, param_type=9), GCS, 191))
        h.feed(_SETPOINT)
        assert h.v.commander.last_offboard is None
        assert h.v.stats["setpoint_rejected_bad_hover_thrust"] == 1


def test_that_a_mission_file_with_a_non_utf8_byte_gets_a_mission_error(tmp_path):
    """Found by test_field160_text_mutations: a stray Latin-1 byte raised UnicodeDecodeError."""
    from companion.errors import MissionError
    from companion.mission import load_mission

    text = (Path(__file__).resolve().parents[2] / "missions" / "field160.yaml").read_bytes()
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(text.replace(b"name:", b"n\xe4me:", 1))
    with pytest.raises(MissionError) as err:
        load_mission(bad)
    assert "not UTF-8" in str(err.value) and "bad.yaml: line" in str(err.value)


@pytest.mark.parametrize("command, params", [
    (510, [math.inf]),            # GET_MESSAGE_INTERVAL: int(inf) raised OverflowError
    (510, [65536.0]),             # ... message_id 65536 did not fit the reply (encode error)
    (511, [-math.inf, 1e6]),      # SET_MESSAGE_INTERVAL
    (512, [math.inf]),            # REQUEST_MESSAGE
    (512, [244.0, -1e30]),        # REQUEST_MESSAGE(MESSAGE_INTERVAL) of a huge inner id
    (176, [math.inf, 6.0, 0.0]),  # DO_SET_MODE base mode
    (176, [1.0, 1e30, 0.0]),      # DO_SET_MODE main mode
])
def test_sim_bridge_commands_with_infinite_or_huge_integer_params(command, params):
    # found by test_truncated_oversized_bad_crc_frames (a derandomized run on the signing
    # branch reached inputs the main branch's run did not): OverflowError out of
    # commands.execute, or a reply that could not be encoded; now a refusal ACK
    from test_sim_bridge_rx_fuzz import GCS
    from test_sim_bridge_rx_fuzz import Harness as BridgeHarness
    p = (params + [0.0] * 7)[:7]
    h = BridgeHarness()
    h.feed(encode(mavlink.MAVLink_command_long_message,
                  dict(target_system=1, target_component=1, command=command, confirmation=0,
                       param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4],
                       param6=p[5], param7=p[6]), GCS, 191))
    h.check()
    results = [k for k in h.v.stats if k.startswith(f"cmd_{command}_result_")]
    assert results and all(not k.endswith("_result_0") for k in results), h.v.stats


def test_sim_bridge_message_interval_of_a_huge_period_fits_int32():
    # found: SET_MESSAGE_INTERVAL with a 3e38 us period, then GET_MESSAGE_INTERVAL -> the
    # MESSAGE_INTERVAL reply's interval_us overflowed int32 (encode error)
    from test_sim_bridge_rx_fuzz import GCS
    from test_sim_bridge_rx_fuzz import Harness as BridgeHarness
    h = BridgeHarness()
    for command, p1, p2 in ((511, 31.0, 3e38), (510, 31.0, 0.0)):
        h.feed(encode(mavlink.MAVLink_command_long_message,
                      dict(target_system=1, target_component=1, command=command,
                           confirmation=0, param1=p1, param2=p2, param3=0.0, param4=0.0,
                           param5=0.0, param6=0.0, param7=0.0), GCS, 191))
    h.check()
    assert h.v.stats["cmd_510_result_0"] == 1
