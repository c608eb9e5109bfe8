"""Pure unit tests of the PX4 emulation pieces (no sockets)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion import frames
from sim_bridge.autopilot.modes import (
    ModeLookupError,
    NavState,
    base_mode,
    control_flags,
    nav_state_from_custom_mode,
    nav_state_from_px4_mode,
)
from sim_bridge.autopilot.setpoints import SetpointRejected, decode_set_attitude_target
from sim_bridge.autopilot.telemetry import StreamSchedule, statustext_chunks

M, G, HOVER = 1.6, 9.8, 0.5


def _frame(msg_id: int, payload: bytes, crc_extra: int) -> bytes:
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msg_id & 0xFFFF,
                      msg_id >> 16)
    crc = mavlink.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return hdr + payload + struct.pack("<H", crc.crc)


def _decode(raw: bytes):
    p = mavlink.MAVLink(None)
    return p.parse_buffer(raw)[0]


def test_that_custom_modes_encode_main_and_sub_mode_like_px4():
    table = {NavState.HOLD: 0x03040000, NavState.TAKEOFF: 0x02040000, NavState.LAND: 0x06040000,
             NavState.RTL: 0x05040000, NavState.OFFBOARD: 0x00060000, NavState.POSCTL: 0x00030000}
    for nav, custom in table.items():
        assert nav.custom_mode == custom
        assert nav_state_from_custom_mode(custom) is nav
    assert nav_state_from_px4_mode(4, 3) is NavState.HOLD
    with pytest.raises(ModeLookupError):
        nav_state_from_px4_mode(4, 4)           # mission: not available
    with pytest.raises(ModeLookupError):
        nav_state_from_px4_mode(99, 0)
    assert base_mode(control_flags(NavState.HOLD, False), False) == 0x1D
    assert base_mode(control_flags(NavState.HOLD, False), True) == 0x9D
    assert base_mode(control_flags(NavState.OFFBOARD, False), False) == 0x01
    assert base_mode(control_flags(NavState.OFFBOARD, True), False) == 0x11
    assert base_mode(control_flags(NavState.OFFBOARD, True), True) == 0x91


def test_that_a_ned_frd_setpoint_becomes_the_plants_enu_flu_euler_and_force():
    q = frames.euler_zyx_to_quat(math.radians(5), math.radians(7), math.radians(-10))  # NED/FRD
    msg = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0x07, list(q), 0, 0, 0, 0.6)
    sp = decode_set_attitude_target(msg, 1.0, M, G, HOVER)
    roll, pitch, yaw = sp.euler_enu_rad
    assert (roll, pitch, yaw) == pytest.approx(frames.euler_ned_to_enu(*np.radians([5, 7, -10])),
                                               abs=1e-9)
    assert math.degrees(yaw) == pytest.approx(100.0)   # yaw -10 deg from North = 100 from East
    assert sp.thrust_n == pytest.approx(0.6 * M * G / HOVER)
    assert sp.attitude and not sp.body_rates


def test_that_type_mask_selects_branches_and_thrust_source():
    rates = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0x80, [1, 0, 0, 0], 0.1, -0.2,
                                                        0.3, 0.4)
    sp = decode_set_attitude_target(rates, 0.0, M, G, HOVER)
    assert not sp.attitude and sp.body_rates
    assert sp.body_rates_flu_rad_s == pytest.approx((0.1, 0.2, -0.3))     # FRD -> FLU
    sp = decode_set_attitude_target(mavlink.MAVLink_set_attitude_target_message(
        0, 1, 1, 0x47, [1, 0, 0, 0], 0, 0, 0, 0.7), 0.0, M, G, HOVER)       # THROTTLE_IGNORE
    assert sp.thrust_n == 0.0
    with pytest.raises(SetpointRejected) as err:
        decode_set_attitude_target(mavlink.MAVLink_set_attitude_target_message(
            0, 1, 1, 0x87, [1, 0, 0, 0], 0, 0, 0, 0.5), 0.0, M, G, HOVER)
    assert err.value.reason == "no_attitude_or_rates"
    # THRUST_BODY_SET: the MAVLink 2 extension thrust_body (FRD, up = -z) replaces thrust.
    base = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0x27, [1, 0, 0, 0], 0, 0, 0, 0.9)
    payload = base.unpacker.pack(0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 1, 1, 0x27)
    raw = _frame(82, payload + struct.pack("<3f", 0.0, 0.0, -0.55), base.crc_extra)
    sp = decode_set_attitude_target(_decode(raw), 0.0, M, G, HOVER)
    assert sp.thrust_norm == pytest.approx(0.55)


def test_that_stream_schedule_hits_its_rate_on_the_tick_grid():
    sched = StreamSchedule({30: 100.0, 32: 30.0, 0: 1.0})
    counts = {30: 0, 32: 0, 0: 0}
    for k in range(1, 2001):            # 10 s of 5 ms ticks
        for mid in sched.due(k * 0.005):
            counts[mid] += 1
    assert counts == {30: pytest.approx(1000, abs=2), 32: pytest.approx(300, abs=2),
                      0: pytest.approx(10, abs=1)}
    sched.set_interval(30, -1, 10.0)
    assert 30 not in sched.due(10.5) and sched.interval_us(30) == -1


def test_that_long_statustexts_are_chunked_with_one_id():
    chunks = statustext_chunks(2, "Arming denied: Resolve system health failures first\t", 7)
    assert [c.text for c in chunks] == ["Arming denied: Resolve system health failures firs", "t\t"]
    assert [(c.id, c.chunk_seq) for c in chunks] == [(7, 0), (7, 1)]
