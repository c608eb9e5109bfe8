"""sim_bridge's SET_POSITION_TARGET_LOCAL_NED decoding (pure): PX4's NaN-per-IGNORE-bit rule,
the body frame, and what PX4 drops."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.autopilot.position_target import PositionTargetDropped, decode_position_target


def _msg(frame=mavlink.MAV_FRAME_LOCAL_NED, mask=0, p=(1.0, 2.0, -3.0), v=(0.5, 0.0, 0.0),
         a=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0):
    return mavlink.MAVLink_set_position_target_local_ned_message(
        7, 1, 1, frame, mask, *p, *v, *a, yaw, yaw_rate)


def test_that_each_ignore_bit_makes_its_component_not_controlled():
    sp = decode_position_target(_msg(mask=4 | 8 | 64 | 128 | 256 | 2048), 1.0, (0, 0, 0),
                                (0, 0, 0), True)
    assert sp.pos_enu_m[:2] == (2.0, 1.0) and math.isnan(sp.pos_enu_m[2])   # z ignored
    assert math.isnan(sp.vel_enu_m_s[1]) and sp.vel_enu_m_s[0] == 0.0       # vx (North) ignored
    assert all(math.isnan(x) for x in sp.acc_enu_m_s2)
    assert (sp.position, sp.velocity, sp.acceleration) == (True, True, False)
    assert sp.yaw_enu_rad == pytest.approx(math.pi / 2) and math.isnan(sp.yaw_rate_enu_rad_s)
    assert sp.stamp_ms == 7 and sp.in_offboard


def test_that_body_ned_rotates_velocity_by_the_attitude_and_never_takes_a_position():
    # vehicle facing North (ENU yaw 90 deg): body forward 1 m/s is North = ENU +y
    sp = decode_position_target(_msg(frame=mavlink.MAV_FRAME_BODY_NED, v=(1.0, 0.0, 0.0)),
                                0.0, (0, 0, 0), (0.0, 0.0, math.pi / 2), True)
    assert all(math.isnan(x) for x in sp.pos_enu_m)
    assert sp.vel_enu_m_s == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    # one ignored axis drops the whole body-frame vector (PX4 tests "any bit")
    sp = decode_position_target(_msg(frame=mavlink.MAV_FRAME_BODY_NED, mask=32), 0.0,
                                (0, 0, 0), (0.0, 0.0, 0.0), True)
    assert all(math.isnan(x) for x in sp.vel_enu_m_s) and not sp.velocity


@pytest.mark.parametrize("kw, reason", [
    (dict(frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT), "unsupported_frame"),
    (dict(mask=512), "force_not_supported"),
    (dict(mask=511), "invalid"),
])
def test_that_px4s_dropped_messages_raise_with_its_text(kw, reason):
    with pytest.raises(PositionTargetDropped) as err:
        decode_position_target(_msg(**kw), 0.0, (0, 0, 0), (0, 0, 0), True)
    assert err.value.reason == reason
    assert err.value.text.startswith("SET_POSITION_TARGET_LOCAL_NED ")
