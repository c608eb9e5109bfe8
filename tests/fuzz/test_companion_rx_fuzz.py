"""Fuzz the companion's MAVLink receive path: bytes -> Codec.parse -> VehicleLifecycle /
StateEstimator.on_message, then step() and stream().

Properties: nothing raises; the parser yields only decoded messages; every SET_ATTITUDE_TARGET
the lifecycle sends has a finite unit quaternion and a thrust in [0, 1]; the state estimate,
when there is one, is finite.  One test uses a real UDP socket on loopback.
"""

from __future__ import annotations

import math
import socket
import time

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from companion.offboard.lifecycle import LifecycleConfig, VehicleLifecycle
from companion.offboard.state_estimate import GeodeticOrigin, StateEstimator
from companion.transport.clock import FakeClock
from companion.transport.link import MavLink
from companion.transport.mavlink_codec import Codec

from _mav_strategies import encode, field_values, mangled, valid_frame_random_payload

SYSID, COMPID, OWN = 1, 1, 250

#: Every message type the companion's handlers read.
RX_TYPES = [mavlink.MAVLink_heartbeat_message, mavlink.MAVLink_attitude_quaternion_message,
            mavlink.MAVLink_local_position_ned_message, mavlink.MAVLink_global_position_int_message,
            mavlink.MAVLink_command_ack_message, mavlink.MAVLink_statustext_message,
            mavlink.MAVLink_param_value_message, mavlink.MAVLink_home_position_message,
            mavlink.MAVLink_extended_sys_state_message, mavlink.MAVLink_sys_status_message]

_PARAM_NAMES = [b"MPC_THR_HOVER", b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"NAV_RCL_ACT",
                b"COM_DISARM_LAND", b"OTHER"]
_IDS = {"param_id": st.sampled_from(_PARAM_NAMES),
        "target_system": st.sampled_from([0, OWN, 7]),
        "command": st.sampled_from([511, 512, 400, 176, 21, 0, 65535])}


class _Sender:
    source_system = OWN

    def __init__(self) -> None:
        self.sent: list = []

    def send(self, spec) -> None:
        self.sent.append(spec)


class Harness:
    """One lifecycle + state estimator fed through a real Codec."""

    def __init__(self) -> None:
        self.clock = FakeClock()
        self.sender = _Sender()
        self.lc = VehicleLifecycle("uav1", SYSID, COMPID, self.sender, self.clock,
                                   LifecycleConfig(mass_kg=1.5))
        self.est = StateEstimator("uav1", SYSID, origin=GeodeticOrigin(-16.4, -71.5, 2300.0))
        self.codec = Codec(OWN, 191)
        # a PX4 quadrotor in STANDBY: the lifecycle leaves CONNECTING for CHECKING
        hb = encode(mavlink.MAVLink_heartbeat_message,
                    dict(type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=3,
                         mavlink_version=3), SYSID, COMPID)
        self.feed(hb)

    def feed(self, data: bytes) -> list:
        msgs = self.codec.parse(data)
        for m in msgs:
            assert m.get_type() != "BAD_DATA"
            self.lc.on_message(m)
            self.est.on_message(m, self.clock.now_s())
        self.lc.step()
        self.lc.stream(thrust_n=14.7, euler_d_rad=(0.0, 0.0, 0.0))
        self.clock.advance(0.05)
        return msgs

    def check(self) -> None:
        for name, f in self.sender.sent:
            if name != "set_attitude_target":
                continue
            assert math.isfinite(f["thrust"]) and 0.0 <= f["thrust"] <= 1.0, f
            q = np.array(f["q"], dtype=float)
            assert np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-6, f
        if self.est.has_data:
            try:
                e = self.est.estimate()
            except ValueError:              # documented: no position pair to align with yet
                return
            for arr in (e.pos_enu_m, e.vel_enu_m_s, e.acc_enu_m_s2, e.euler_rad,
                        e.body_rate_flu_rad_s):
                assert np.all(np.isfinite(arr)), e


@given(st.lists(st.binary(max_size=600), min_size=1, max_size=8))
def test_random_bytes(chunks):
    h = Harness()
    for c in chunks:
        h.feed(c)
    h.check()


@given(st.lists(valid_frame_random_payload(SYSID, COMPID), min_size=1, max_size=6))
def test_valid_frames_random_payload(frames):
    h = Harness()
    for f in frames:
        h.feed(f)
    h.check()


@st.composite
def _extreme_frame(draw):
    cls = draw(st.sampled_from(RX_TYPES))
    fields = draw(field_values(cls, {k: v for k, v in _IDS.items() if k in cls.fieldnames}))
    return encode(cls, fields, SYSID, draw(st.sampled_from([COMPID, 0, 190])))


@given(st.lists(_extreme_frame(), min_size=1, max_size=12), st.integers(0, 60))
def test_valid_messages_extreme_values(frames, extra_ticks):
    h = Harness()
    for f in frames:
        assert h.feed(f), "a pymavlink-encoded frame must decode"
    for _ in range(extra_ticks):            # let timers / checks run on what arrived
        h.feed(b"")
    h.check()


@given(st.lists(st.one_of(_extreme_frame(), valid_frame_random_payload(SYSID, COMPID))
                .flatmap(mangled), min_size=1, max_size=6))
def test_truncated_oversized_bad_crc_frames(frames):
    h = Harness()
    for f in frames:
        h.feed(f)
    h.check()


def _heartbeat(seq: int) -> bytes:
    return encode(mavlink.MAVLink_heartbeat_message,
                  dict(type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=3,
                       mavlink_version=3), SYSID, COMPID, seq)


@given(st.lists(st.one_of(st.binary(min_size=1, max_size=300),
                          valid_frame_random_payload(SYSID, COMPID).flatmap(mangled)),
                min_size=1, max_size=4))
def test_udp_loopback_garbage_then_heartbeats(datagrams):
    """Real socket: garbage datagrams never raise out of poll(), and the link recovers: of
    20 HEARTBEATs sent afterwards (one datagram each) the last ones arrive."""
    with MavLink("udpin:127.0.0.1:0") as link:
        port = link._transport._sock.getsockname()[1]
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for d in datagrams:
                tx.sendto(d, ("127.0.0.1", port))
            for i in range(20):
                tx.sendto(_heartbeat(i), ("127.0.0.1", port))
            got: list = []
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                got += link.poll()
                if any(m.get_type() == "HEARTBEAT" and m.get_seq() == 19 for m in got):
                    break
                link.wait_readable(0.05)
        finally:
            tx.close()
    assert all(m.get_type() != "BAD_DATA" for m in got)
    assert any(m.get_type() == "HEARTBEAT" and m.get_seq() == 19 for m in got), \
        [m.get_type() for m in got]
