"""Bad input never crashes or stalls sim_bridge; every rejection is counted by reason."""

from __future__ import annotations

import math
import random
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from _sb_client import running_bridge

pytestmark = pytest.mark.timeout(60)


def _packet(msg, sysid=255, compid=190) -> bytes:
    return msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid))


def _heartbeat_bytes() -> bytes:
    return _packet(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))


def _unknown_id_packet(msg_id: int = 42424) -> bytes:
    payload = b"\x01\x02\x03"
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msg_id & 0xFFFF,
                      msg_id >> 16)
    return hdr + payload + b"\x00\x00"


def _still_alive(c, bridge) -> None:
    """The vehicle still advances time and answers a command."""
    t0 = c.sim_time_s()
    # Right after a flood the bridge's socket still holds junk that its flood guard drops
    # wholesale, so one command can be lost on the way in, as on a real link: retry like a
    # GCS (MAVSDK: 1 + 3 retries).  A dead or stalled plant still fails: no try is answered.
    assert c.command_result_retried(512, 148) == 0
    c.recv("ATTITUDE", cond=lambda m: m.time_boot_ms / 1000 > t0 + 0.2)
    assert bridge.error is None


def test_that_garbage_bad_crc_truncated_and_unknown_ids_are_counted_not_fatal():
    with running_bridge(speed=2.0) as (bridge, (c,)):
        # the default per-poll budget (256): these 21 datagrams are no flood and must all be
        # read, however many of them a loaded plant finds queued at one poll
        sock, addr = c.conn.port, ("127.0.0.1", bridge.endpoints[0][0][0].local_port)
        rng = random.Random(1)
        good = _heartbeat_bytes()
        bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
        cases = {
            "rx_garbage_bytes": [bytes(rng.randrange(1, 253) for _ in range(200))
                                 for _ in range(5)],
            "rx_bad_crc": [bad_crc] * 4,
            "rx_truncated": [good[: len(good) // 2]] * 3,
            "rx_unknown_msg_id": [_unknown_id_packet()] * 3,
        }
        for datagrams in cases.values():
            for d in datagrams:
                sock.sendto(d, addr)
        sock.sendto(bytes(60000), addr)                     # oversized zero datagram
        sock.sendto(b"", addr)                              # empty datagram
        # valid packets glued behind garbage in one datagram still get through
        sock.sendto(b"\x00\x13\x37" + good + bad_crc + good, addr)
        time.sleep(0.3)
        _still_alive(c, bridge)
        st = bridge.stats()["sysid1"]
        for key in cases:
            assert st.get("offboard." + key, 0) > 0, (key, st)
        assert st["offboard.rx_bad_crc"] >= 5
        assert st["offboard.rx_packets"] >= 2


def test_that_out_of_range_fields_are_rejected_with_px4_results():
    with running_bridge(speed=2.0) as (bridge, (c,)):
        c.wait_ready()
        assert c.command_result(400, math.nan) == mavlink.MAV_RESULT_UNSUPPORTED
        assert c.command_result(400, math.inf) == mavlink.MAV_RESULT_UNSUPPORTED
        assert c.command_result(511, 30, math.nan) == mavlink.MAV_RESULT_FAILED
        assert c.command_result(511, 1e9, 1000) == mavlink.MAV_RESULT_FAILED
        assert c.command_result(176, 1, 1e9, -5) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        c.mav.set_mode_send(1, 1, 0xFFFFFFFF)
        assert c.recv("COMMAND_ACK").result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert c.param_read(index=32000, timeout_s=0.5) is None
        c.send_attitude(q=(1e30, 0, 0, 0), thrust=1e30)
        c.send_attitude(q=(1, 0, 0, 0), thrust=0.5, rates=(math.inf, 0, 0), type_mask=0x00)
        time.sleep(0.2)
        _still_alive(c, bridge)
        st = bridge.stats()["sysid1"]
        assert st["setpoint_rejected_thrust_out_of_range"] == 1
        assert st["setpoint_rejected_nan"] == 1
        assert not c.wait_heartbeat().base_mode & 128


def test_that_a_flood_is_dropped_and_counted_while_the_plant_keeps_running():
    with running_bridge(speed=2.0) as (bridge, (c,)):
        endpoint = bridge.endpoints[0][0][0]
        # A small per-poll budget, so that the flood outruns it whatever the machine's load:
        # with the default 256 an idle plant drained ~20 datagrams a poll and never dropped.
        endpoint.max_datagrams_per_poll = 16
        sock, addr = c.conn.port, ("127.0.0.1", endpoint.local_port)
        junk = _unknown_id_packet()
        t_end = time.monotonic() + 1.0
        sent = 0
        while time.monotonic() < t_end:
            for _ in range(200):
                try:
                    sock.sendto(junk, addr)
                    sent += 1
                except BlockingIOError:
                    pass
            c.conn.recv_match(blocking=False)               # keep our own buffer moving
        _still_alive(c, bridge)
        st = bridge.stats()["sysid1"]
        handled = st.get("offboard.rx_unknown_msg_id", 0) + st.get("offboard.rx_flood_dropped", 0)
        assert st.get("offboard.rx_flood_dropped", 0) > 0, st
        assert handled > 0.3 * sent
