"""Tier 3: the companion on real loopback UDP against recording PX4 peers.

The companion runs as a subprocess (``_companion_driver.py``: the fleet runner, wall clock,
a hover controller) so that SIGINT is a real signal; each peer plays one PX4 SITL instance
(``_px4_udp_peer.py``) and records what the companion sends and when.  Every test has a hard
timeout and fails (never skips) when it expires.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.transport.mavlink_codec import MODE_LAND, MODE_OFFBOARD

from _px4_udp_peer import Px4Script, UdpPx4Peer, free_udp_port

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DRIVER = HERE / "_companion_driver.py"


def _start_companion(ports, sysids, *extra):
    args = [sys.executable, str(DRIVER)]
    for p, s in zip(ports, sysids):
        args += ["--connect", f"udpin:127.0.0.1:{p}", "--sysid", str(s)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(args + [str(x) for x in extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _finish(proc, timeout_s):
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            proc.communicate(timeout=2)
        except subprocess.TimeoutExpired:
            proc.kill()
        pytest.fail(f"companion did not finish within {timeout_s} s")
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    assert lines, f"no result from companion (rc {proc.returncode}); stderr:\n{err[-2000:]}"
    return proc.returncode, json.loads(lines[-1])


def _wait(cond, timeout_s, what):
    t_end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > t_end:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def _of(received, name, command=None):
    return [(t, m) for t, m in received
            if m.get_type() == name and (command is None or m.command == command)]


@pytest.mark.timeout(40)
def test_that_the_companion_streams_before_offboard_at_rate_with_heartbeat(tmp_path):
    port = free_udp_port()
    with UdpPx4Peer(1, port) as peer:
        proc = _start_companion([port], [1], "--duration", "3", "--rate", "100",
                                "--tlog", tmp_path / "flight")
        rc, res = _finish(proc, 30)
        received, heartbeats = peer.snapshot()
    assert rc == 0 and res["status"] == "COMPLETED", res
    sp = _of(received, "SET_ATTITUDE_TARGET")
    modes = [(t, m) for t, m in _of(received, "COMMAND_LONG", 176) if m.param2 == 6.0]
    arms = [(t, m) for t, m in _of(received, "COMMAND_LONG", 400) if m.param1 == 1.0]
    assert modes and arms
    t_mode, t_arm = modes[0][0], arms[0][0]
    # order: stream >= 1 s and >= 100 setpoints, then Offboard, then arm
    assert len([t for t, _ in sp if t < t_mode]) >= 100
    assert t_mode - sp[0][0] >= 1.0
    assert t_arm > t_mode
    assert any(t_mode < t < t_arm and cm == MODE_OFFBOARD.custom_mode for t, cm, _ in heartbeats)
    # content of every setpoint
    for _, m in sp:
        assert m.type_mask == 0x07
        assert (m.target_system, m.target_component) == (1, 1)
        assert 0.0 <= m.thrust <= 1.0
        assert abs(np.linalg.norm(m.q) - 1.0) < 1e-6
    flying = [t for t, m in sp if t > t_arm + 0.2]
    hover_sp = [m.thrust for t, m in sp if t_arm + 2.0 < t]
    assert max(hover_sp) > 0.3        # the controller's thrust went through MPC_THR_HOVER
    # Rate and jitter while flying (configured 100 Hz), from the kernel arrival times of the
    # datagrams (the peer's own scheduling is not in them; the companion's still is, and a
    # loaded CI machine delays a process by a few ms now and then).
    #   PX4 needs: a setpoint stream faster than 2 Hz (a gap < 500 ms) and no gap reaching
    #   COM_OF_LOSS_T (1 s default; the fake's too), else it leaves Offboard.
    #   The companion promises: its configured rate, on a fixed grid, no bursts.
    # So: the median period is the configured one (a bursty or drifting loop fails this, load
    # does not move a median); the mean rate keeps >= 90 % (after a stall the runner catches
    # up a bounded number of periods and drops the rest, so a stalled machine can lose a few
    # ticks, but a loop that sleeps a full period after its work or runs at half rate fails);
    # 99 % of the periods are < 50 ms (5 periods) and the longest < 250 ms, a quarter of
    # COM_OF_LOSS_T and half of PX4's 2 Hz minimum: a stall that long is a real failsafe risk.
    span = flying[-1] - flying[0]
    rate = (len(flying) - 1) / span
    dt = np.diff(flying)
    jitter = (f"rate {rate:.1f} Hz, median {np.median(dt) * 1e3:.2f} ms, "
              f"p99 {np.percentile(dt, 99) * 1e3:.1f} ms, max {dt.max() * 1e3:.1f} ms")
    assert len(flying) >= 150, jitter
    assert abs(np.median(dt) - 0.01) < 0.001, jitter
    assert rate >= 0.90 * 100.0, jitter
    assert np.percentile(dt, 99) < 0.05, jitter
    assert dt.max() < 0.25, jitter
    # the companion's own HEARTBEAT at 1 Hz as an onboard controller, component 191; PX4 only
    # reports an onboard computer lost after COM_OBC_LOSS_T (5 s default): +-0.25 s per beat
    # still fails a wrong rate (0.5 or 2 Hz) or a heartbeat tied to something else.
    hbs = _of(received, "HEARTBEAT")
    assert all(m.type == 18 and m.autopilot == 8 and m.get_srcComponent() == 191 for _, m in hbs)
    hb_dt = np.diff([t for t, _ in hbs])
    assert len(hbs) >= 3 and np.all(np.abs(hb_dt - 1.0) < 0.25), hb_dt
    assert abs(np.median(hb_dt) - 1.0) < 0.05, hb_dt
    # the .tlog holds both directions and pymavlink reads it
    from pymavlink import mavutil
    tlog = mavutil.mavlink_connection(str(tmp_path / "flight.0.tlog"))
    types = {}
    while (m := tlog.recv_match()) is not None:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    assert types.get("SET_ATTITUDE_TARGET", 0) == len(sp)
    assert types.get("HEARTBEAT", 0) > len(hbs)        # ours and the vehicle's
    assert types.get("LOCAL_POSITION_NED", 0) > 50


@pytest.mark.timeout(40)
def test_that_sigint_mid_flight_lands_all_and_streams_until_out_of_offboard():
    ports = [free_udp_port(), free_udp_port()]
    scripts = [Px4Script(), Px4Script(east_offset_m=5.0)]
    t0 = time.monotonic()       # one time base for both peers: t_sig is compared with both
    with UdpPx4Peer(1, ports[0], scripts[0], t0=t0) as p1, \
            UdpPx4Peer(2, ports[1], scripts[1], t0=t0) as p2:
        proc = _start_companion(ports, [1, 2])
        _wait(lambda: p1.px4.z_up_m > 1.5 and p2.px4.z_up_m > 1.5, 25, "both vehicles airborne")
        t_sig = p1.now()
        proc.send_signal(signal.SIGINT)
        rc, res = _finish(proc, 30)
        peers = [p1.snapshot(), p2.snapshot()]
        disarmed = [not p1.px4.armed, not p2.px4.armed]
    assert res["status"] == "INTERRUPTED" and rc == 10, res
    assert all(disarmed)
    t_lands = []
    for received, heartbeats in peers:
        lands = _of(received, "COMMAND_LONG", 21)
        assert lands, "no NAV_LAND after SIGINT"
        t_land = lands[0][0]
        assert 0.0 <= t_land - t_sig < 0.5
        t_lands.append(t_land)
        t_hb_land = next(t for t, cm, _ in heartbeats if t > t_land and cm == MODE_LAND.custom_mode)
        sp_after = [t for t, _ in _of(received, "SET_ATTITUDE_TARGET") if t > t_land]
        assert sp_after and sp_after[-1] >= t_hb_land - 0.05, "stream stopped while in Offboard"
    assert abs(t_lands[0] - t_lands[1]) < 0.1


@pytest.mark.timeout(40)
def test_that_a_px4_failsafe_mid_flight_is_reported():
    port = free_udp_port()
    with UdpPx4Peer(1, port, Px4Script(failsafe_at_s=6.0)) as peer:
        proc = _start_companion([port], [1])
        rc, res = _finish(proc, 35)
        received, _ = peer.snapshot()
    assert res["status"] == "PX4_FAILSAFE" and rc == 14, res
    assert "AUTO.RTL" in res["message"] and "Failsafe activated" in res["message"]
    assert _of(received, "COMMAND_LONG", 21), "failsafe vehicle was not landed"


@pytest.mark.timeout(30)
def test_that_an_unusable_connection_string_fails_before_arming():
    proc = subprocess.Popen(
        [sys.executable, str(DRIVER), "--connect", "udpin:203.0.113.7:14540", "--sysid", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)
    rc, res = _finish(proc, 20)
    assert res["status"] == "PREFLIGHT_FAILED" and rc == 11, res
    assert "udpin:203.0.113.7:14540" in res["message"] and not res["armed_any"]
