"""Tier 3: the companion's telemetry set-up (SET_MESSAGE_INTERVAL) as a recording PX4 peer
sees it on real loopback UDP (same harness as test_recording_peer.py)."""

from __future__ import annotations

import pytest
from test_recording_peer import _finish, _of, _start_companion

from companion.offboard.lifecycle import DEFAULT_STREAM_RATES_HZ
from companion.transport.mavlink_codec import MavResult

from _px4_udp_peer import Px4Script, UdpPx4Peer, free_udp_port


@pytest.mark.timeout(40)
def test_that_the_peer_sees_the_interval_commands_before_the_stream_and_the_restore_after():
    port = free_udp_port()
    with UdpPx4Peer(1, port) as peer:
        proc = _start_companion([port], [1], "--duration", "2", "--rate", "100")
        rc, res = _finish(proc, 30)
        received, _ = peer.snapshot()
        periods = dict(peer.px4.periods)
    assert rc == 0 and res["status"] == "COMPLETED", res
    cmds = _of(received, "COMMAND_LONG", 511)
    sp = _of(received, "SET_ATTITUDE_TARGET")
    n = len(DEFAULT_STREAM_RATES_HZ)
    setup, restore = cmds[:n], cmds[n:]
    assert [int(m.param1) for _, m in setup] == [mid for mid, _ in DEFAULT_STREAM_RATES_HZ]
    assert max(t for t, _ in setup) < sp[0][0]            # all before the first setpoint
    for (_, m), (_, hz) in zip(setup, DEFAULT_STREAM_RATES_HZ):
        assert m.param2 == (-1.0 if hz == 0 else round(1e6 / hz))
        assert (m.param3, m.param4, m.param7) == (0.0, 0.0, 0.0)
        assert (m.target_system, m.target_component) == (1, 1)
    # at the end every accepted stream is put back to its default rate (interval 0)
    accepted = {31, 32, 33, 242, 245}                     # the streams the fake has
    assert {int(m.param1) for _, m in restore} == accepted
    assert all(m.param2 == 0.0 for _, m in restore)
    assert min(t for t, _ in restore) > max(t for t, _ in setup)
    assert periods["local"] == pytest.approx(1 / 30)      # restored


@pytest.mark.timeout(40)
def test_that_a_peer_without_set_message_interval_is_still_flown():
    port = free_udp_port()
    with UdpPx4Peer(1, port, Px4Script(message_interval_result=MavResult.UNSUPPORTED)) as peer:
        proc = _start_companion([port], [1], "--duration", "2", "--rate", "100")
        rc, res = _finish(proc, 30)
        received, _ = peer.snapshot()
    assert rc == 0 and res["status"] == "COMPLETED", res
    assert len(_of(received, "COMMAND_LONG", 511)) == 1     # asked once, then left alone
