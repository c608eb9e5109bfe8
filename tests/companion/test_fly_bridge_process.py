"""`companion fly --sitl`'s plant process: starts, reports its ports, stops; a failed start is a
clear error (and leaves nothing running)."""

from __future__ import annotations

import dataclasses
import socket
from pathlib import Path

import pytest

from companion.fly import BridgeProcess, SitlBridgeError, lockstep_bridge_fields
from companion.mission import load_mission
from companion.sitl import sitl_bridge_config
from sim_bridge.config import free_udp_port_block

ROOT = Path(__file__).resolve().parents[2]
FIELD160 = ROOT / "missions" / "field160.yaml"


@pytest.mark.timeout(90)
def test_that_the_bridge_process_binds_its_ports_and_stops_on_request(tmp_path):
    local = free_udp_port_block(3)
    remote = free_udp_port_block(3, start=local + 10)
    cfg = sitl_bridge_config(load_mission(FIELD160), 1.0, local, remote)
    bp = BridgeProcess(cfg, tmp_path / "sim_bridge.log")
    with bp:
        assert bp.running
        assert [p["offboard_local"] for p in bp.ready["ports"]] == [local, local + 1, local + 2]
        assert [p["offboard_remote"] for p in bp.ready["ports"]] == [remote, remote + 1,
                                                                     remote + 2]
    assert not bp.running and bp.proc.returncode == 0
    stats = bp.stats()
    assert stats is not None and stats["sim_time_s"] >= 0.0 and "sysid1" in stats["stats"]


@pytest.mark.timeout(90)
def test_that_a_bridge_that_cannot_start_is_a_clear_error(tmp_path):
    local = free_udp_port_block(3)
    remote = free_udp_port_block(3, start=local + 10)
    cfg = sitl_bridge_config(load_mission(FIELD160), 1.0, local, remote)
    bp = BridgeProcess(cfg, tmp_path / "b.log")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", local + 1))          # the plant's second port is in use
        with pytest.raises(SitlBridgeError, match="exited with status 1"):
            bp.start()
    assert not bp.running


def test_that_lockstep_needs_a_setpoint_period_of_whole_10_ms():
    assert lockstep_bridge_fields(0.01)["lockstep_strict"] is True
    assert lockstep_bridge_fields(0.02)["lockstep_period_s"] == 0.02
    with pytest.raises(SitlBridgeError, match="multiple of 10 ms"):
        lockstep_bridge_fields(1 / 250)


@pytest.mark.timeout(90)
def test_that_the_bridge_process_serves_system_ids_in_any_order(tmp_path):
    from pymavlink import mavutil

    mission = load_mission(FIELD160)
    vehicles = tuple(dataclasses.replace(v, mavlink=dataclasses.replace(v.mavlink, system_id=s))
                     for v, s in zip(mission.vehicles, (1, 5, 3)))
    mission = dataclasses.replace(mission, vehicles=vehicles)
    local = free_udp_port_block(3)
    remote = free_udp_port_block(3, start=local + 10)
    conns = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{remote + i}") for i in range(3)]
    try:
        with BridgeProcess(sitl_bridge_config(mission, 1.0, local, remote),
                           tmp_path / "b.log") as bp:
            assert bp.ready["sysids"] == [1, 5, 3]
            heard = []
            for c in conns:
                hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
                assert hb is not None
                heard.append(hb.get_srcSystem())
        assert heard == [1, 5, 3]
    finally:
        for c in conns:
            c.close()
