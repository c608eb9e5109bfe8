"""PeerExchange on real UDP sockets on loopback: two companions exchange their messages,
plan progress and "land all" through MavLink links."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from companion.distributed.peer_link import PeerExchange
from companion.formation.agent import NeighbourMessage
from companion.mission.load import load_mission

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _until(pred, what: str, timeout_s: float = 5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.005)
    raise AssertionError(f"{what} did not arrive within {timeout_s} s")


def test_two_companions_exchange_over_udp():
    mission = load_mission(FIELD160)
    port = _free_port()
    uav2 = PeerExchange(mission, "uav2", f"udpin:127.0.0.1:{port}").connect()
    uav3 = PeerExchange(mission, "uav3", f"udpout:127.0.0.1:{port}").connect()
    try:
        m3 = NeighbourMessage("uav3", 0.0, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.0, 0.0, 0.5),
                              (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        uav3.publish(1005.0, m3)           # udpout speaks first: the udpin side learns it
        _until(lambda: "uav3" in uav2.poll() or "uav3" in uav2.receiver.latest, "uav3's message")
        got = uav2.heard(mission_start_fleet_s=1000.0)["uav3"]
        assert got.t_s == pytest.approx(5.0)
        assert got.pos_enu_m == pytest.approx((1.0, 2.0, 3.0))
        assert got.offset_enu_m == pytest.approx((0.0, 1.0, 0.0))
        m2 = NeighbourMessage("uav2", 5.01, (4.0, 5.0, 6.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                              (0.0, -1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        uav2.publish(1005.01, m2)
        uav2.land_all()
        _until(lambda: uav3.poll() is not None and uav3.receiver.land_all_from == "uav2",
               "land all")
        assert uav3.heard(1000.0)["uav2"].pos_enu_m == pytest.approx((4.0, 5.0, 6.0))
        assert uav3.decode_errors == [] and uav2.decode_errors == []
        with pytest.raises(ValueError, match="will not publish a message of 'uav2'"):
            uav3.publish(1006.0, m2)
    finally:
        uav2.close()
        uav3.close()


def test_unknown_vehicle_is_named():
    with pytest.raises(ValueError, match="'uav7' is not in the mission"):
        PeerExchange(load_mission(FIELD160), "uav7", "udpout:127.0.0.1:9")
