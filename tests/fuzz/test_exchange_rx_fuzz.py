"""Fuzz the neighbour-exchange receive path: any message of the exchange's types from a known
companion either completes a finite NeighbourMessage, updates the plan progress, or raises
ExchangeDecodeError naming the field; nothing else raises and ``latest`` never goes back."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from companion.transport.mavlink_codec import Codec
from companion.transport.neighbour_exchange import ExchangeDecodeError, ExchangeReceiver

from _mav_strategies import encode, field_values, mangled, valid_frame_random_payload

TYPES = [mavlink.MAVLink_local_position_ned_message,
         mavlink.MAVLink_position_target_local_ned_message,
         mavlink.MAVLink_named_value_float_message, mavlink.MAVLink_named_value_int_message,
         mavlink.MAVLink_command_long_message, mavlink.MAVLink_heartbeat_message]
_IDS = {"coordinate_frame": st.sampled_from([1, 7, 8]),
        "type_mask": st.sampled_from([3135, 3072, 0]),
        "name": st.sampled_from([b"T_MISSION", b"PHASE", b"OTHER"]),
        "time_boot_ms": st.integers(0, 5000), "command": st.sampled_from([21, 400]),
        "target_system": st.sampled_from([0, 2])}


@st.composite
def _message(draw):
    cls = draw(st.sampled_from(TYPES))
    return encode(cls, draw(field_values(cls, _IDS)), draw(st.sampled_from([2, 3, 9])),
                  draw(st.sampled_from([191, 1])))


def _check(rx: ExchangeReceiver, data: bytes) -> None:
    before = {v: r.stamp_s for v, r in rx.latest.items()}
    for msg in Codec(0, 0).parse(data):
        try:
            rx.feed(msg)
        except ExchangeDecodeError as exc:
            assert "from uav" in str(exc)
    for vid, r in rx.latest.items():
        assert r.stamp_s >= before.get(vid, -math.inf)
        m = r.message
        for v in (m.pos_enu_m, m.vel_enu_m_s, m.acc_enu_m_s2, m.offset_enu_m, m.offset_vel,
                  m.offset_acc):
            assert all(math.isfinite(c) for c in v)
    if rx.progress is not None:
        assert math.isfinite(rx.progress.mission_t_s)


@given(st.lists(_message(), min_size=1, max_size=12))
def test_exchange_messages_never_raise_anything_but_a_named_decode_error(frames):
    rx = ExchangeReceiver({2: "uav2", 3: "uav3"})
    for f in frames:
        _check(rx, f)


@given(st.data())
def test_mangled_and_random_frames_never_raise(data):
    rx = ExchangeReceiver({2: "uav2"})
    frame = data.draw(valid_frame_random_payload(src_system=2, src_component=191))
    _check(rx, data.draw(mangled(frame)))
