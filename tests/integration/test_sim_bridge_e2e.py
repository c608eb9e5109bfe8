"""Tier 3: the companion (subprocess, VehicleClock) flies two sim_bridge vehicles at --speed 2.

The bridge runs in this process (its own thread, free ports, no GCS link); the companion is the
integration driver (fleet runner + hover controller).  Fails on timeout, never skips.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest
from test_recording_peer import DRIVER, ROOT, _finish

from _px4_udp_peer import free_udp_port

SPEED = 2.0


def _free_port_pair() -> int:
    """A UDP port p with p and p + 1 both free (vehicle i uses base + i)."""
    import socket
    for _ in range(50):
        p = free_udp_port()
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", p + 1))
            return p
        except OSError:
            continue
    raise AssertionError("no free pair of UDP ports")


@pytest.mark.timeout(90)
def test_that_the_companion_flies_sim_bridge_vehicles_at_speed_and_lands_them():
    from sim_bridge.bridge import SimBridge
    from sim_bridge.config import BridgeConfig

    local, remote = _free_port_pair(), _free_port_pair()
    while abs(remote - local) < 2:
        remote = _free_port_pair()
    remote2 = remote + 1
    cfg = BridgeConfig(n_vehicles=2, speed=SPEED, local_base_port=local,
                       remote_base_port=remote, gcs_remote_port=None, bind_host="127.0.0.1")
    max_up_m = [0.0, 0.0]
    stop = threading.Event()
    with SimBridge(cfg) as bridge:
        def watch() -> None:
            while not stop.is_set():
                for i in range(2):
                    max_up_m[i] = max(max_up_m[i], float(bridge.fleet.state(i).pos_enu_m[2]))
                time.sleep(0.05)
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        args = [sys.executable, str(DRIVER), "--connect", f"udpin:127.0.0.1:{remote}",
                "--sysid", "1", "--connect", f"udpin:127.0.0.1:{remote2}", "--sysid", "2",
                "--duration", "6", "--z-ref", "2", "--vehicle-clock"]
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)
        rc, res = _finish(proc, 80)
        stop.set()
        watcher.join(1.0)
        armed = [v.commander.armed for v in bridge.vehicles]
        assert bridge.error is None, bridge.error
    assert rc == 0 and res["status"] == "COMPLETED", res
    # the clock measured the plant's pace: the declared speed, less if the machine was loaded
    # (this driver's clock is not told the declared speed: its fit carries ~0.1 % of noise)
    assert 0.5 * SPEED < res["clock_rate"] <= SPEED * 1.01
    assert res["mission_time_s"] >= 6.0
    assert all(p == "landed" for p in res["phases"].values())
    assert min(max_up_m) > 1.5, max_up_m
    assert not any(armed)
