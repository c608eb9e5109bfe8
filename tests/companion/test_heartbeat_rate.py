"""``transport.heartbeat_rate_hz`` sets the rate of the companion's HEARTBEAT on its links
(real UDP loopback, real pymavlink decoding, explicit clock time)."""

from __future__ import annotations

import copy
import socket
from pathlib import Path

import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink

from companion.mission import mission_from_dict
from companion.offboard.wiring import endpoints_from_mission
from companion.transport.link import DEFAULT_COMPANION_SYSID

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"


def _heartbeats_sent(rate_hz: float, span_s: float) -> list[int]:
    """Companion HEARTBEATs received by a plain UDP socket while the link is serviced every
    50 ms of clock time for ``span_s``; returns their source system ids."""
    doc = copy.deepcopy(yaml.safe_load(FIELD160.read_text()))
    doc["transport"]["heartbeat_rate_hz"] = rate_hz
    mission = mission_from_dict(doc)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(0.5)
        url = f"udpout:127.0.0.1:{rx.getsockname()[1]}"
        (link,) = {id(e.link): e.link for e in endpoints_from_mission(mission, [url])}.values()
        with link:
            for k in range(int(round(span_s / 0.05)) + 1):
                link.service(k * 0.05)
            parser = mavlink.MAVLink(None)
            got = []
            while True:
                try:
                    data = rx.recv(65536)
                except TimeoutError:
                    break
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "HEARTBEAT":
                        got.append(msg.get_srcSystem())
    return got


@pytest.mark.timeout(30)
@pytest.mark.parametrize("rate_hz, expected", [(1.0, 3), (4.0, 9), (0.5, 2)])
def test_that_the_companion_heartbeat_follows_the_mission_rate(rate_hz, expected):
    # clock times 0 .. 2 s: at 1 Hz beats at 0, 1, 2 s; at 4 Hz every 0.25 s; at 0.5 Hz 0, 2 s
    got = _heartbeats_sent(rate_hz, 2.0)
    assert len(got) == expected, got
    assert set(got) == {DEFAULT_COMPANION_SYSID}      # the companion's own system id
