"""The start protocol and "land all" of one companion per drone
(companion.distributed.peer_controller), over real MAVLink on loopback UDP through the relay:
a follower's gate opens when its receive_from row is ready, the leader's when everybody is;
a peer's "land all" becomes this companion's land request."""

from __future__ import annotations

import threading
import time

import pytest

from companion.distributed.peer_controller import PeerController
from companion.distributed.peer_link import PeerExchange
from companion.distributed.relay import Relay
from companion.mission import load_mission
from companion.plan import build_flight_plan
from companion.recording import TickRecorder
from companion.transport.mavlink_codec import MavState


@pytest.fixture(scope="module")
def mission():
    return load_mission("missions/field160.yaml")


@pytest.fixture()
def fleet(mission):
    relay = Relay(0)
    th = threading.Thread(target=relay.run, daemon=True)
    th.start()
    plan = build_flight_plan(mission)
    ids = [v.id for v in mission.vehicles]
    peers = {v: PeerExchange(mission, v, f"udpout:127.0.0.1:{relay.port}").connect()
             for v in ids}
    ctls = {v: PeerController(mission, v, plan, peers[v],
                              TickRecorder(ids, "uav1", [], 32.0), lambda: 100.0)
            for v in ids}
    yield peers, ctls
    relay.stop = True
    th.join(2.0)
    relay.sock.close()
    for p in peers.values():
        p.close()


def _exchange(peers, sends, until, timeout_s: float = 3.0) -> None:
    """Send (again every 50 ms, as the 5 Hz HEARTBEAT does) and read every link until
    ``until()`` holds (loopback: milliseconds)."""
    deadline = time.monotonic() + timeout_s
    next_send = 0.0
    while not until():
        assert time.monotonic() < deadline, {v: p.status for v, p in peers.items()}
        if time.monotonic() >= next_send:
            for vid, ready, armed in sends:
                peers[vid].send_heartbeat(ready, armed)
            next_send = time.monotonic() + 0.05
        for p in peers.values():
            p.poll()
        time.sleep(0.005)


def test_gates_follow_the_receive_from_graph(fleet):
    peers, ctls = fleet
    # everybody announces itself (the relay learns the addresses), all STANDBY
    _exchange(peers, [(v, False, False) for v in peers],
              lambda: all(len(p.status) == 2 for p in peers.values()))
    assert ctls["uav1"].need_ready == ("uav2", "uav3")
    assert ctls["uav2"].need_ready == ("uav1",)
    assert ctls["uav3"].need_ready == ("uav2",)
    assert not any(c.start_gate() for c in ctls.values())
    assert "['uav2']" in ctls["uav3"].waiting_for()
    # uav2 ready: uav3 (listens to uav2) may go, the leader still waits for uav3
    _exchange(peers, [("uav2", True, False)],
              lambda: peers["uav3"].status["uav2"][0] == MavState.ACTIVE
              and peers["uav1"].status["uav2"][0] == MavState.ACTIVE)
    assert ctls["uav3"].start_gate()
    assert not ctls["uav1"].start_gate() and not ctls["uav2"].start_gate()
    assert "['uav3']" in ctls["uav1"].waiting_for()
    # all ready, uav3 armed
    _exchange(peers, [("uav1", True, False), ("uav3", True, True)],
              lambda: peers["uav1"].status["uav3"] == (MavState.ACTIVE, True)
              and peers["uav2"].status["uav1"][0] == MavState.ACTIVE)
    assert all(c.start_gate() for c in ctls.values())
    assert peers["uav2"].status["uav3"] == (int(MavState.ACTIVE), True)


def test_land_all_from_a_peer_is_a_land_request(fleet):
    peers, ctls = fleet
    _exchange(peers, [(v, True, False) for v in peers],
              lambda: all(len(p.status) == 2 for p in peers.values()))
    assert ctls["uav3"].land_request() is None
    peers["uav1"].land_all()
    _exchange(peers, [], lambda: peers["uav3"].receiver.land_all_from == "uav1")
    assert ctls["uav3"].land_request() == "uav3: land all from uav1"
    assert ctls["uav3"].events[-1]["event"] == "land_all_received"
