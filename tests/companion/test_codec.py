"""Tier 1: the MAVLink codec (no sockets)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from companion import frames
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import (
    AttitudeTargetMask,
    MavCmd,
    MavParamType,
    Px4AutoSubMode,
    Px4MainMode,
    Px4Mode,
)


def _ned_euler_of(spec):
    q = np.array(spec[1]["q"])
    return np.degrees(frames.quat_to_euler_zyx(q))


def test_that_attitude_target_ignores_body_rates_only():
    # Fixture / Test
    name, f = codec.encode_attitude_target(1000, 3, 1, 0.5, euler_enu_flu_rad=(0.0, 0.0, 0.0))
    # Assert
    assert name == "set_attitude_target"
    assert f["type_mask"] == 0x07 == AttitudeTargetMask.ATTITUDE_AND_THRUST
    assert not f["type_mask"] & AttitudeTargetMask.ATTITUDE_IGNORE
    assert not f["type_mask"] & AttitudeTargetMask.THROTTLE_IGNORE
    assert (f["target_system"], f["target_component"]) == (3, 1)
    assert f["time_boot_ms"] == 1000


@pytest.mark.parametrize("euler_enu_deg, euler_ned_deg", [
    ((0, 0, 0), (0, 0, 90)),          # facing East in ENU = yaw 90 deg in NED
    ((0, 0, 90), (0, 0, 0)),          # facing North
    ((0, 0, 30), (0, 0, 60)),
    ((5, -7, 100), (5, 7, -10)),      # all three angles at once: (phi, -theta, 90 - psi)
    ((20, 0, 90), (20, 0, 0)),        # roll right-wing-down is the same sign in FLU and FRD
    ((0, 10, 90), (0, -10, 0)),       # FLU pitch nose-down = FRD pitch negative
])
def test_that_enu_attitude_maps_to_the_ned_quaternion(euler_enu_deg, euler_ned_deg):
    spec = codec.encode_attitude_target(0, 1, 1, 0.5,
                                        euler_enu_flu_rad=np.radians(euler_enu_deg))
    q = np.array(spec[1]["q"])
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    got = _ned_euler_of(spec)
    np.testing.assert_allclose(got, euler_ned_deg, atol=1e-9)


def test_that_quaternion_input_matches_euler_input():
    e = np.radians([3.0, -4.0, 123.0])
    a = codec.encode_attitude_target(0, 1, 1, 0.4, euler_enu_flu_rad=e)
    b = codec.encode_attitude_target(0, 1, 1, 0.4, q_flu2enu_wxyz=frames.euler_zyx_to_quat(*e))
    np.testing.assert_allclose(a[1]["q"], b[1]["q"], atol=1e-12)


def test_that_sitl_observed_quaternions_mean_roll_right_and_pitch_up():
    # PX4 SITL: q=[0.98481,0.17365,0,0] -> roll +20 deg; [0.98481,0,0.17365,0] -> pitch +20 deg
    # (nose up, FRD).  The same attitudes seen from ENU/FLU, yaw North:
    roll = codec.encode_attitude_target(0, 1, 1, 0.5,
                                        euler_enu_flu_rad=np.radians([20, 0, 90]))[1]["q"]
    pitch_up = codec.encode_attitude_target(0, 1, 1, 0.5,
                                            euler_enu_flu_rad=np.radians([0, -20, 90]))[1]["q"]
    np.testing.assert_allclose(roll, [0.98481, 0.17365, 0, 0], atol=1e-5)
    np.testing.assert_allclose(pitch_up, [0.98481, 0, 0.17365, 0], atol=1e-5)


def test_that_thrust_is_normalized_through_hover_and_clamped():
    m, g = 1.6, 9.8
    assert codec.normalize_thrust(m * g, 0.5, m, g) == pytest.approx(0.5)
    assert codec.normalize_thrust(m * g, 0.62, m, g) == pytest.approx(0.62)
    assert codec.normalize_thrust(1.5 * m * g, 0.5, m, g) == pytest.approx(0.75)
    assert codec.normalize_thrust(10 * m * g, 0.5, m, g) == 1.0
    assert codec.normalize_thrust(-3.0, 0.5, m, g) == 0.0
    assert codec.normalize_thrust(math.nan, 0.5, m, g) == 0.0


@pytest.mark.parametrize("hover", [0.0, 1.0, -0.1, 1.2, math.nan])
def test_that_hover_thrust_outside_open_unit_interval_is_refused(hover):
    with pytest.raises(ValueError, match="MPC_THR_HOVER .* outside \\(0, 1\\)"):
        codec.normalize_thrust(10.0, hover, 1.6, 9.8)


@pytest.mark.parametrize("thrust", [-0.01, 1.01, math.nan])
def test_that_an_unnormalized_thrust_is_not_encoded(thrust):
    with pytest.raises(ValueError, match="thrust_norm"):
        codec.encode_attitude_target(0, 1, 1, thrust, euler_enu_flu_rad=(0, 0, 0))


def test_that_set_attitude_target_round_trips_through_pymavlink():
    c = codec.Codec(250, 191)
    spec = codec.encode_attitude_target(123456, 2, 1, 0.61,
                                        euler_enu_flu_rad=np.radians([5, -7, 100]))
    data = c.encode(spec)
    assert data[0] == 0xFD                       # MAVLink 2 frame
    (msg,) = codec.message_from_bytes(data)
    assert msg.get_type() == "SET_ATTITUDE_TARGET"
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (250, 191)
    assert (msg.target_system, msg.target_component, msg.type_mask) == (2, 1, 0x07)
    assert msg.time_boot_ms == 123456
    np.testing.assert_allclose(msg.q, spec[1]["q"], atol=1e-7)   # float32 on the wire
    assert msg.thrust == pytest.approx(0.61, abs=1e-7)
    assert codec.spec_message_id(spec) == 82


def test_that_companion_heartbeat_is_an_onboard_controller_without_autopilot():
    name, f = codec.encode_heartbeat_companion()
    assert name == "heartbeat"
    assert f["type"] == codec.MavType.ONBOARD_CONTROLLER == 18
    assert f["autopilot"] == codec.MavAutopilot.INVALID == 8


def test_that_commands_use_named_values_and_nan_for_unset_params():
    _, f = codec.encode_set_mode(1, 1, codec.MODE_OFFBOARD)
    assert f["command"] == MavCmd.DO_SET_MODE == 176
    assert (f["param1"], f["param2"], f["param3"]) == (1.0, 6.0, 0.0)
    assert math.isnan(f["param4"])
    _, f = codec.encode_set_mode(1, 1, codec.MODE_HOLD)
    assert (f["param2"], f["param3"]) == (4.0, 3.0)
    _, f = codec.encode_arm(2, 1, True)
    assert (f["command"], f["param1"], f["param2"]) == (400, 1.0, 0.0)
    _, f = codec.encode_land(2, 1)
    assert f["command"] == 21 and all(math.isnan(f[f"param{i}"]) for i in range(1, 8))


@pytest.mark.parametrize("mode, custom", [
    (Px4Mode(Px4MainMode.OFFBOARD), 0x00060000),
    (Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER), 0x03040000),
    (Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.LAND), 0x06040000),
    (Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.RTL), 0x05040000),
    (Px4Mode(Px4MainMode.POSCTL), 196608),
])
def test_that_px4_custom_mode_encoding_matches_px4(mode, custom):
    assert mode.custom_mode == custom
    assert Px4Mode.from_custom_mode(custom) == mode


def test_that_mode_names_read_like_px4():
    assert str(codec.MODE_LAND) == "AUTO.LAND"
    assert str(codec.MODE_OFFBOARD) == "OFFBOARD"
    assert "UNKNOWN" in str(Px4Mode(42))


def test_that_int32_parameters_are_decoded_bytewise():
    wire = struct.unpack("<f", struct.pack("<i", 10040))[0]       # ~1.4e-41 on the wire
    assert wire < 1e-30
    assert codec.decode_param_value(wire, MavParamType.INT32) == 10040
    assert codec.decode_param_value(codec.encode_param_value_bytewise(-1, MavParamType.INT32),
                                    MavParamType.INT32) == -1
    assert codec.decode_param_value(0.5, MavParamType.REAL32) == 0.5


def test_that_chunked_statustext_is_reassembled_in_order():
    a = codec.StatusTextAssembler()
    assert a.feed(0.0, 1, 1, 2, "Arming denied: Resolve system health failures firs", 7, 0) == []
    (done,) = a.feed(0.01, 1, 1, 2, "t\t", 7, 1)
    assert done.text == "Arming denied: Resolve system health failures first"
    assert (done.sysid, done.severity) == (1, 2)
    (single,) = a.feed(0.1, 1, 1, 6, "Armed by external command\t")
    assert single.text == "Armed by external command"


def test_that_interleaved_statustexts_of_two_vehicles_do_not_mix():
    a = codec.StatusTextAssembler()
    first = "x" * 50
    assert a.feed(0, 1, 1, 2, first, 1, 0) == []
    assert a.feed(0, 2, 1, 2, "y" * 50, 1, 0) == []
    (t1,) = a.feed(0, 1, 1, 2, "end1", 1, 1)
    (t2,) = a.feed(0, 2, 1, 2, "end2", 1, 1)
    assert t1.text == first + "end1" and t2.text == "y" * 50 + "end2"


def test_that_a_stale_partial_statustext_is_flushed():
    a = codec.StatusTextAssembler(stale_s=1.0)
    a.feed(0.0, 1, 1, 3, "z" * 50, 9, 0)
    out = a.feed(5.0, 1, 1, 6, "later")
    assert [t.text for t in out] == ["z" * 50, "later"]


def test_that_param_request_is_by_name():
    name, f = codec.encode_param_request_read(1, 1, "MPC_THR_HOVER")
    assert name == "param_request_read" and f["param_index"] == -1
    with pytest.raises(ValueError):
        codec.encode_param_request_read(1, 1, "A_NAME_LONGER_THAN_16")


def test_that_set_message_interval_encodes_px4_interval_semantics():
    _, f = codec.encode_set_message_interval(3, 1, 31, 50.0)
    assert f["command"] == MavCmd.SET_MESSAGE_INTERVAL == 511
    assert (f["target_system"], f["target_component"]) == (3, 1)
    assert f["param1"] == 31.0 and f["param2"] == 20000.0
    # p3..p7 zero, not NaN: PX4 answers FAILED to a non-zero p3/p4/p7
    assert [f[f"param{k}"] for k in range(3, 8)] == [0.0] * 5
    assert codec.encode_set_message_interval(3, 1, 30, codec.STREAM_OFF)[1]["param2"] == -1.0
    assert codec.encode_set_message_interval(3, 1, 30, codec.STREAM_DEFAULT)[1]["param2"] == 0.0
    with pytest.raises(ValueError):
        codec.encode_set_message_interval(3, 1, 30, -1.0)
    assert codec.message_name(31) == "ATTITUDE_QUATERNION"
    assert codec.message_name(54321) == "MSG_54321"


def test_that_a_position_target_is_local_ned_and_decodes_back_to_the_same_enu_in_the_plant():
    from sim_bridge.autopilot.position_target import decode_position_target

    origin = (3.0, -2.0, 0.5)                    # the vehicle's local NED origin, mission ENU
    target = codec.PositionTarget((5.0, 1.0, 2.5), (1.0, -0.5, 0.2), (0.3, 0.1, -0.4),
                                  math.radians(30.0))
    spec = codec.encode_position_target(4321, 3, 1, target, origin)
    (msg,) = codec.message_from_bytes(codec.Codec(250, 191).encode(spec))
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (msg.target_system, msg.target_component) == (3, 1)
    assert (msg.coordinate_frame, msg.type_mask) == (1, 2048)    # LOCAL_NED; yaw rate ignored
    # local NED: North = ENU y - origin y, East = ENU x - origin x, Down = -(z - origin z)
    assert (msg.x, msg.y, msg.z) == pytest.approx((3.0, 2.0, -2.0), abs=1e-6)
    assert (msg.vx, msg.vy, msg.vz) == pytest.approx((-0.5, 1.0, -0.2), abs=1e-6)
    assert (msg.afx, msg.afy, msg.afz) == pytest.approx((0.1, 0.3, 0.4), abs=1e-6)
    assert msg.yaw == pytest.approx(math.radians(60.0), abs=1e-6)   # heading from North, cw
    sp = decode_position_target(msg, 0.0, origin, (0.0, 0.0, 0.0), True)
    assert sp.pos_enu_m == pytest.approx(target.pos_enu_m, abs=1e-6)
    assert sp.vel_enu_m_s == pytest.approx(target.vel_enu_m_s, abs=1e-6)
    assert sp.acc_enu_m_s2 == pytest.approx(target.acc_enu_m_s2, abs=1e-6)
    assert sp.yaw_enu_rad == pytest.approx(target.yaw_enu_rad, abs=1e-6)
    assert (sp.position, sp.velocity, sp.acceleration) == (True, True, True)
    assert math.isnan(sp.yaw_rate_enu_rad_s)


def test_that_a_non_finite_position_target_is_not_encoded():
    bad = codec.PositionTarget((math.nan, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="non-finite position target"):
        codec.encode_position_target(0, 1, 1, bad, (0.0, 0.0, 0.0))
