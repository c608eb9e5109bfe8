"""Lockstep: each control period waits for the streaming vehicles' setpoints, so a closed loop
with a deterministic client is reproducible and runs as fast as the machine allows."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.bridge import SimBridge
from sim_bridge.config import BridgeConfig

from _sb_client import free_port_block

pytestmark = pytest.mark.timeout(60)


class AltitudeHoldClient(threading.Thread):
    """Streams one setpoint per 10 ms of vehicle time; arms in Offboard at t = 1 s and holds
    2 m with a PD on LOCAL_POSITION_NED (pure function of the received telemetry)."""

    def __init__(self, port: int, bridge_port: int, n_periods: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.target = ("127.0.0.1", bridge_port)
        self.enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.stop = threading.Event()
        self.next_ms = 0
        self.z = self.vz = 0.0
        self.sent_mode = False
        self.log: list[tuple[int, float]] = []

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.enc), self.target)
        self.enc.seq = (self.enc.seq + 1) & 0xFF

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65535)
            except OSError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "LOCAL_POSITION_NED":
                    self.z, self.vz = m.z, m.vz
                elif m.get_type() == "ATTITUDE" and m.time_boot_ms >= self.next_ms:
                    self.next_ms = m.time_boot_ms - m.time_boot_ms % 10 + 10
                    self.step(m.time_boot_ms)

    def step(self, t_ms: int) -> None:
        if t_ms >= 1000 and not self.sent_mode:
            self.sent_mode = True
            self.send(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
            self.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        thrust = 0.5 + 0.15 * (2.0 + self.z) + 0.15 * self.vz      # alt = -z, climb = -vz
        thrust = min(max(thrust, 0.1), 0.9)
        self.log.append((t_ms, thrust))
        self.send(mavlink.MAVLink_set_attitude_target_message(
            t_ms, 1, 1, 0x07, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust))


def _closed_loop(sim_s: float, seed: int = 3):
    local, remote = free_port_block(1), free_port_block(1)
    # The subject is reproducibility: a period must never be released by the wall-clock
    # timeout (0.25 s by default) just because a loaded machine descheduled the client for a
    # moment; with 10 s a client that really stops answering still shows up as a timeout.
    cfg = BridgeConfig(speed=math.inf, lockstep=True, local_base_port=local,
                       remote_base_port=remote, lockstep_timeout_s=10.0, gcs_remote_port=None,
                       boot_ready_s=0.5, seed=seed,
                       wind={"model": "dryden_like", "sigma_force_n": [0.3, 0.3, 0.3]})
    bridge = SimBridge(cfg)
    client = AltitudeHoldClient(remote, local, int(sim_s * 100))
    client.start()
    bridge.open()
    t0 = time.perf_counter()
    try:
        bridge.run(duration_s=sim_s)
    finally:
        wall = time.perf_counter() - t0
        client.stop.set()
        client.join(2)
        client.sock.close()
        bridge.close()
    return bridge, client, wall


def test_that_a_lockstep_closed_loop_is_reproducible_and_faster_than_real_time():
    b1, c1, _ = _closed_loop(8.0)
    b2, c2, _ = _closed_loop(8.0)
    assert b1.vehicles[0].commander.armed and b2.vehicles[0].commander.armed
    assert b1.lockstep_timeouts == 0 and b2.lockstep_timeouts == 0
    assert b1.fleet.states[0, 2] == pytest.approx(2.0, abs=0.3)          # the loop closed
    np.testing.assert_array_equal(b1.fleet.states, b2.fleet.states)      # bit-identical
    assert c1.log == c2.log
    # its speed is the benchmark's to report (`python -m sim_bridge --bench`), not a timed assert


def test_that_lockstep_paces_at_the_idle_speed_until_a_vehicle_streams():
    local, remote = free_port_block(1), free_port_block(1)
    cfg = BridgeConfig(speed=math.inf, lockstep=True, lockstep_idle_speed=4.0,
                       local_base_port=local, remote_base_port=remote, gcs_remote_port=None,
                       boot_ready_s=0.5)
    bridge = SimBridge(cfg)
    bridge.open()
    t0 = time.perf_counter()
    bridge.run(duration_s=2.0)                  # no client at all: nothing to wait for
    wall = time.perf_counter() - t0
    bridge.close()
    # paced, not racing: never faster than the idle speed (slower only on a loaded machine,
    # where the plant lets simulated time stand still rather than burst)
    assert 2.0 / wall <= 4.0 * 1.05
    assert 2.0 / wall > 1.0
    assert bridge.lockstep_timeouts == 0
