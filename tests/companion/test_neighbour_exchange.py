"""The neighbour-state exchange on real pymavlink bytes: round trips, ids, frames, ordering."""

from __future__ import annotations

import numpy as np
import pytest

from companion.formation.agent import NeighbourMessage
from companion.transport.mavlink_codec import Codec
from companion.transport.neighbour_exchange import (
    COMPANION_COMPONENT_ID,
    ExchangeDecodeError,
    ExchangeReceiver,
    encode_land_all,
    encode_neighbour_message,
    encode_plan_progress,
)

MSG = NeighbourMessage("uav2", 12.34, (10.5, -3.25, 5.0), (1.5, 0.25, -0.1),
                       (0.3, -0.2, 0.05), (-3.0, 4.0, 0.0), (0.01, -0.02, 0.0),
                       (0.001, 0.0, -0.003))


def _wire(specs, sysid=2, compid=COMPANION_COMPONENT_ID):
    codec = Codec(sysid, compid)
    data = b"".join(codec.encode(s) for s in specs)
    return Codec(0, 0).parse(data)


def _close(a, b, tol=1e-5):
    assert np.allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=tol), (a, b)


def test_neighbour_message_round_trip_on_the_wire():
    rx = ExchangeReceiver({1: "uav1", 2: "uav2"})
    msgs = _wire(encode_neighbour_message(100.25, MSG))
    assert [m.get_type() for m in msgs] == ["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED",
                                            "POSITION_TARGET_LOCAL_NED"]
    done = [rx.feed(m) for m in msgs]
    assert done == [None, None, "uav2"]
    got = rx.latest["uav2"]
    assert got.stamp_s == pytest.approx(100.25)
    m = got.message
    assert m.vehicle_id == "uav2" and m.t_s == pytest.approx(100.25)
    for name in ("pos_enu_m", "vel_enu_m_s", "acc_enu_m_s2", "offset_enu_m", "offset_vel",
                 "offset_acc"):
        _close(getattr(m, name), getattr(MSG, name))


def test_wire_is_local_ned_of_the_mission_frame():
    est, acc, off = _wire(encode_neighbour_message(1.0, MSG))
    # ENU (10.5 E, -3.25 N, 5 up) -> NED (x = -3.25 N, y = 10.5 E, z = -5 down)
    _close((est.x, est.y, est.z), (-3.25, 10.5, -5.0))
    assert acc.coordinate_frame == 1 and off.coordinate_frame == 7
    _close((off.x, off.y, off.z), (4.0, -3.0, 0.0))
    assert est.get_srcSystem() == 2 and est.get_srcComponent() == 191


def test_parts_of_one_stamp_complete_in_any_order_and_old_stamps_are_dropped():
    rx = ExchangeReceiver({2: "uav2"})
    new = _wire(encode_neighbour_message(2.0, MSG))
    old = _wire(encode_neighbour_message(1.0, MSG))
    assert rx.feed(new[2]) is None and rx.feed(new[0]) is None
    assert rx.feed(old[1]) is None           # older stamp than the set being assembled
    assert rx.feed(new[1]) == "uav2"
    assert [rx.feed(m) for m in old] == [None, None, None]
    assert rx.latest["uav2"].stamp_s == pytest.approx(2.0)
    assert rx.dropped == 4


def test_other_components_and_unknown_systems_are_ignored():
    rx = ExchangeReceiver({2: "uav2"})
    for m in _wire(encode_neighbour_message(1.0, MSG), compid=1):     # the autopilot's own
        assert rx.feed(m) is None
    for m in _wire(encode_neighbour_message(1.0, MSG), sysid=9):
        assert rx.feed(m) is None
    assert rx.latest == {}


def test_plan_progress_and_land_all():
    rx = ExchangeReceiver({1: "uav1"})
    for m in _wire(encode_plan_progress(50.0, 37.5, "coverage"), sysid=1):
        rx.feed(m)
    assert rx.progress is not None
    assert (rx.progress.stamp_s, rx.progress.mission_t_s, rx.progress.phase) == (
        50.0, 37.5, "coverage")
    assert rx.land_all_from is None
    (cmd,) = _wire([encode_land_all()], sysid=1)
    assert cmd.get_type() == "COMMAND_LONG" and cmd.target_system == 0
    rx.feed(cmd)
    assert rx.land_all_from == "uav1"


def test_bad_offset_frame_is_named():
    rx = ExchangeReceiver({2: "uav2"})
    est, acc, off = encode_neighbour_message(1.0, MSG)
    off[1]["coordinate_frame"] = 8
    (m,) = _wire([off])
    with pytest.raises(ExchangeDecodeError, match="coordinate_frame 8"):
        rx.feed(m)


def test_non_finite_field_is_named():
    rx = ExchangeReceiver({2: "uav2"})
    specs = encode_neighbour_message(1.0, MSG)
    specs[0][1]["vx"] = float("nan")
    with pytest.raises(ExchangeDecodeError, match="LOCAL_POSITION_NED vx/vy/vz from uav2"):
        for m in _wire(specs):
            rx.feed(m)


def test_stamp_out_of_range():
    with pytest.raises(ValueError, match="uint32"):
        encode_neighbour_message(-1.0, MSG)
    with pytest.raises(ValueError, match="unknown phase"):
        encode_plan_progress(1.0, 1.0, "cruise")
