"""The companions' UDP fan-out relay (companion.distributed.relay), on real loopback sockets
with real exchange messages: everything reaches every other peer, nothing returns to its
sender, and ``--drop`` cuts one companion off by the leader's mission time only."""

from __future__ import annotations

import socket
import threading

import pytest

from companion.distributed.relay import Relay, parse_drop
from companion.transport.mavlink_codec import Codec
from companion.transport.neighbour_exchange import COMPANION_COMPONENT_ID, encode_plan_progress


def _peer():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def _progress(sysid: int, t: float) -> bytes:
    c = Codec(sysid, COMPANION_COMPONENT_ID)
    return b"".join(c.encode(m) for m in encode_plan_progress(100.0 + t, t, "coverage"))


def test_parse_drop():
    assert parse_drop("3@8-10") == (3, 8.0, 10.0)
    with pytest.raises(ValueError, match="SYSID@T0-T1"):
        parse_drop("3:8-10")
    with pytest.raises(ValueError, match="T0 must be < T1"):
        parse_drop("3@10-8")


def test_fan_out_and_drop_by_leader_mission_time():
    relay = Relay(0, drop=(3, 8.0, 10.0), leader_sysid=1)
    th = threading.Thread(target=relay.run, daemon=True)
    th.start()
    peers = {sid: _peer() for sid in (1, 2, 3)}
    dst = ("127.0.0.1", relay.port)
    try:
        # each announces itself; then the relay knows all three
        for sid, s in peers.items():
            s.sendto(_progress(sid, 0.0), dst)
        for sid, s in peers.items():
            for _ in range(3 - sid):            # the ones that joined after it
                s.recvfrom(65535)

        def send_and_collect(t: float):
            peers[1].sendto(_progress(1, t), dst)
            got = {}
            for sid in (2, 3):
                peers[sid].settimeout(0.3)
                try:
                    got[sid] = peers[sid].recvfrom(65535)[0]
                except socket.timeout:
                    got[sid] = None
            peers[1].settimeout(0.3)
            with pytest.raises(socket.timeout):      # never back to its sender
                peers[1].recvfrom(65535)
            return got

        before = send_and_collect(5.0)
        assert before[2] is not None and before[3] is not None
        during = send_and_collect(8.5)
        assert during[2] is not None and during[3] is None
        after = send_and_collect(10.0)
        assert after[2] is not None and after[3] is not None
        assert relay.stats["dropped_fault"] == 1
    finally:
        relay.stop = True
        th.join(2.0)
        relay.sock.close()
        for s in peers.values():
            s.close()
