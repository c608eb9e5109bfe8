"""Fuzz sim_bridge's receive path: datagrams -> UdpEndpoint._parse -> EmulatedVehicle.handle
(commander, commands, params, SET_ATTITUDE_TARGET decoding), then telemetry and encoding.

Properties: nothing raises; the endpoint yields only decoded messages; an applied offboard
setpoint is finite with thrust in [0, 1] (force >= 0) and, with attitude, a unit quaternion;
REAL32 parameters stay finite; every reply encodes.  One test uses real UDP on loopback.
"""

from __future__ import annotations

import math
import socket
import time

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.autopilot.params import ParamType
from sim_bridge.autopilot.telemetry import GeodeticOrigin
from sim_bridge.autopilot.vehicle import EmulatedVehicle, VehicleLink
from sim_bridge.bridge import ONBOARD_RATES_HZ
from sim_bridge.endpoint import UdpEndpoint

from _mav_strategies import encode, field_values, mangled, valid_frame_random_payload

SYSID, GCS = 1, 250

RX_TYPES = [mavlink.MAVLink_set_attitude_target_message, mavlink.MAVLink_heartbeat_message,
            mavlink.MAVLink_command_long_message, mavlink.MAVLink_command_int_message,
            mavlink.MAVLink_set_mode_message, mavlink.MAVLink_param_request_read_message,
            mavlink.MAVLink_param_request_list_message, mavlink.MAVLink_param_set_message,
            mavlink.MAVLink_ping_message, mavlink.MAVLink_timesync_message]

_IDS = {"target_system": st.sampled_from([SYSID, 0, 9]),
        "target_component": st.sampled_from([1, 0, 5]),
        "command": st.sampled_from([400, 176, 22, 21, 20, 511, 510, 512, 520, 410, 185, 0]),
        "param_id": st.sampled_from([b"MPC_THR_HOVER", b"COM_OF_LOSS_T", b"MAV_SYS_ID",
                                     b"_HASH_CHECK", b"NOPE", b""]),
        "type_mask": st.sampled_from([0x07, 0x00, 0x20 | 0x07, 0x40, 0x80, 0x87, 0xFF])}


class Harness:
    def __init__(self) -> None:
        self.link = VehicleLink("offboard", ONBOARD_RATES_HZ)
        self.v = EmulatedVehicle(0, SYSID, 1.5, 9.81, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0,
                                 GeodeticOrigin(-16.4, -71.5, 2300.0), 0.0, [self.link])
        self.ep = UdpEndpoint("fuzz", 0, "127.0.0.1", 9, SYSID)   # never opened: no socket
        self.t = 0.0

    def feed(self, data: bytes) -> list:
        out: list = []
        self.ep._parse(data, out)
        for m in out:
            assert not isinstance(m, (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown))
            self.v.handle(m, self.link)
        self.t += 0.01
        self.v.t_s = self.t
        self.v.emit_telemetry(self.t, 0.01)
        self.ep.send_many(self.link.outbox)      # encodes every reply (no socket: not sent)
        self.link.outbox.clear()
        return out

    def check(self) -> None:
        sp = self.v.commander.last_offboard
        if sp is not None:
            assert math.isfinite(sp.thrust_norm) and 0.0 <= sp.thrust_norm <= 1.0, sp
            assert math.isfinite(sp.thrust_n) and sp.thrust_n >= 0.0, sp
            assert all(math.isfinite(r) for r in sp.body_rates_flu_rad_s), sp
            if sp.attitude:
                assert abs(math.sqrt(sum(c * c for c in sp.q_frd2ned_wxyz)) - 1.0) <= 1e-2, sp
                assert all(math.isfinite(a) for a in sp.euler_enu_rad), sp
        for p in self.v.params.all():
            if p.param_type is ParamType.REAL32:
                assert math.isfinite(p.value), p
        assert self.ep.stats["tx_encode_error"] == 0, self.ep.stats


@given(st.lists(st.binary(max_size=600), min_size=1, max_size=8))
def test_random_bytes(chunks):
    h = Harness()
    for c in chunks:
        h.feed(c)
    h.check()


@given(st.lists(valid_frame_random_payload(GCS, 191), min_size=1, max_size=6))
def test_valid_frames_random_payload(frames):
    h = Harness()
    for f in frames:
        h.feed(f)
    h.check()


@st.composite
def _extreme_frame(draw):
    cls = draw(st.sampled_from(RX_TYPES))
    fields = draw(field_values(cls, {k: v for k, v in _IDS.items() if k in cls.fieldnames}))
    return encode(cls, fields, draw(st.sampled_from([GCS, SYSID])), draw(st.sampled_from([191, 1])))


@given(st.lists(_extreme_frame(), min_size=1, max_size=12))
def test_valid_messages_extreme_values(frames):
    h = Harness()
    for f in frames:
        assert h.feed(f), "a pymavlink-encoded frame must decode"
    h.check()


@given(st.lists(st.one_of(_extreme_frame(), valid_frame_random_payload(GCS, 191))
                .flatmap(mangled), min_size=1, max_size=6))
def test_truncated_oversized_bad_crc_frames(frames):
    h = Harness()
    for f in frames:
        h.feed(f)
    h.check()


def _heartbeat(seq: int) -> bytes:
    return encode(mavlink.MAVLink_heartbeat_message,
                  dict(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
                       mavlink_version=3), GCS, 191, seq)


@given(st.lists(st.one_of(st.binary(min_size=1, max_size=1500),
                          valid_frame_random_payload(GCS, 191).flatmap(mangled)),
                min_size=1, max_size=4))
def test_udp_loopback_garbage_then_heartbeat(datagrams):
    """Real socket: poll() never raises, and a HEARTBEAT after the garbage arrives (each
    datagram is parsed on its own)."""
    ep = UdpEndpoint("fuzz", 0, "127.0.0.1", 9, SYSID, bind_host="127.0.0.1")
    ep.open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in datagrams:
            tx.sendto(d, ("127.0.0.1", ep.local_port))
        tx.sendto(_heartbeat(42), ("127.0.0.1", ep.local_port))
        got: list = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not any(
                m.get_type() == "HEARTBEAT" and m.get_seq() == 42 for m in got):
            got += ep.poll()
            time.sleep(0.002)
    finally:
        tx.close()
        ep.close()
    assert all(not isinstance(m, mavlink.MAVLink_bad_data) for m in got)
    assert any(m.get_type() == "HEARTBEAT" and m.get_seq() == 42 for m in got), ep.stats


_SETPOINT = encode(mavlink.MAVLink_set_attitude_target_message,
                   dict(time_boot_ms=0, target_system=SYSID, target_component=1, type_mask=7,
                        q=[1.0, 0.0, 0.0, 0.0], body_roll_rate=0.0, body_pitch_rate=0.0,
                        body_yaw_rate=0.0, thrust=0.5), GCS, 191)


@given(st.sampled_from([b"MPC_THR_HOVER", b"MPC_THR_MIN", b"COM_OF_LOSS_T"]),
       st.one_of(st.sampled_from([0.0, -0.0, -0.5, 1e-45, 1e38, -1e38]), st.floats(width=32)))
def test_param_set_then_setpoint(name, value):
    """Any PARAM_SET of a thrust-related parameter, then a valid setpoint."""
    h = Harness()
    h.feed(encode(mavlink.MAVLink_param_set_message,
                  dict(target_system=SYSID, target_component=1, param_id=name,
                       param_value=value, param_type=9), GCS, 191))
    h.feed(_SETPOINT)
    h.check()
