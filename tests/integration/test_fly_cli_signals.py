"""Tier 3 (MAVLink): the real `companion fly` CLI in flight -- Ctrl-C / SIGTERM and a vehicle
whose link goes silent -- against sim_bridge running in this process.

The mission is field160 with a long hover at working height (so the vehicles are in the air,
under formation control, when the test acts); the CLI connects with ``--connect
udpin:127.0.0.1:<port>`` per vehicle (wall clock, bridge at speed 1).  A watcher thread polls
every bridge vehicle (armed, height, PX4 mode, failsafe) for the whole run; the CLI's .tlogs
show what it streamed and what the vehicles reported.  Fails on timeout, never skips.
"""

from __future__ import annotations

import json
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from companion.offboard.runner import ExitStatus

from _fly_cli import (
    COMPANION_SYSID,
    BridgeWatcher,
    CliRun,
    UdpRelay,
    bridge_config,
    ensure_stopped,
    finish_cli,
    fly_args,
    free_block,
    mission_variant,
    start_cli,
)
from _px4_udp_peer import free_udp_port

N = 3
PX4_MAIN_MODE_OFFBOARD = 6
AIRBORNE_M = 1.0
COM_OBL_RC_ACT_LAND = 4          # docs/deployment.md: offboard loss -> Land


def _hovering_mission(tmp_path: Path, **safety) -> Path:
    def mutate(doc: dict) -> None:
        doc["timing"]["hover_after_takeoff_s"] = 30.0     # hold at working height
        doc["timing"]["land_timeout_s"] = 15.0            # bound the wait for a lost vehicle
        doc["safety"].update(safety)
    return mission_variant(tmp_path, mutate)


def _bridge(mission: Path, params: dict | None = None):
    from sim_bridge.bridge import SimBridge

    local = free_block(N)
    remote = free_block(N, avoid=(local,))
    return SimBridge(bridge_config(mission, N, local, remote, speed=1.0, params=params)), remote


def _wait_airborne(watcher: BridgeWatcher, proc, timeout_s: float = 30.0) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if all(watcher.height_m(i) > AIRBORNE_M for i in range(N)):
            return
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"companion fly exited ({proc.returncode}) before take-off\n"
                                 f"{out[-3000:]}\n{err[-3000:]}")
        time.sleep(0.02)
    raise AssertionError(f"vehicles not above {AIRBORNE_M} m after {timeout_s} s: "
                         f"{[round(watcher.height_m(i), 2) for i in range(N)]}")


def _tlog(path: Path):
    """[(t_unix_s, msg)] of one .tlog."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while True:
            m = conn.recv_match()
            if m is None:
                return out
            out.append((float(m._timestamp), m))
    finally:
        conn.close()


def _assert_all_down_and_disarmed(bridge, watcher: BridgeWatcher) -> None:
    watcher.sample()
    assert bridge.error is None, bridge.error
    assert not any(watcher.armed()), watcher.armed()
    heights = [watcher.height_m(i) for i in range(N)]
    assert max(heights) < 0.1, heights


def _assert_outputs(out: Path, status: ExitStatus) -> dict:
    assert (out / "log.csv").stat().st_size > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "fly" and summary["flight_status"] == status.name, summary
    assert len(sorted(out.glob("mavlink-*.tlog"))) == N
    return summary


# --- Ctrl-C / SIGTERM in flight --------------------------------------------------------------

@dataclass
class _Interrupted:
    sig: signal.Signals
    run: CliRun
    traces: list
    watcher: BridgeWatcher
    t_sig: float
    t_exit: float
    armed_after: list
    heights_after: list
    bridge_error: BaseException | None
    out: Path


@pytest.fixture(scope="module", params=[signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def interrupted(request, tmp_path_factory) -> _Interrupted:
    """One flight per signal: airborne under formation control, then the signal."""
    sig = request.param
    tmp_path = tmp_path_factory.mktemp(f"fly-{sig.name}")
    mission = _hovering_mission(tmp_path)
    bridge, remote = _bridge(mission)
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher:
        proc = start_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote + i}" for i in range(N)],
                                  out))
        try:
            _wait_airborne(watcher, proc)
            assert all(watcher.mode_names(i)[-1] == "OFFBOARD" for i in range(N))
            t_sig = time.time()
            proc.send_signal(sig)
            run = finish_cli(proc, 40)
        finally:
            ensure_stopped(proc)
        t_exit = time.time()
        watcher.sample()
        return _Interrupted(sig, run, watcher.traces, watcher, t_sig, t_exit, watcher.armed(),
                            [watcher.height_m(i) for i in range(N)], bridge.error, out)


@pytest.mark.timeout(60)
def test_that_a_signal_in_flight_lands_every_vehicle_at_once_and_exits_interrupted(interrupted):
    f = interrupted
    sig, run, traces, watcher, t_sig, t_exit, out = (f.sig, f.run, f.traces, f.watcher,
                                                     f.t_sig, f.t_exit, f.out)
    assert f.bridge_error is None, f.bridge_error
    assert not any(f.armed_after), f.armed_after
    assert max(f.heights_after) < 0.1, f.heights_after
    assert run.returncode == ExitStatus.INTERRUPTED.exit_code, run
    first = run.stdout.splitlines()[0]
    assert first.startswith("flight: INTERRUPTED:") and sig.name in first, run
    for vid in ("uav1", "uav2", "uav3"):
        assert f"{vid}: landed" in run.stdout, run

    # every vehicle was switched to Land at once, promptly, and landed and disarmed
    land_t = [watcher.first_entry(i, "LAND", after=t_sig) for i in range(N)]
    assert all(t is not None for t in land_t), [tr.modes for tr in traces]
    assert max(land_t) - t_sig < 1.0, [t - t_sig for t in land_t]
    assert max(land_t) - min(land_t) < 0.2, [t - t_sig for t in land_t]
    for i, tr in enumerate(traces):
        assert tr.max_up_m > AIRBORNE_M
        assert not tr.failsafe, f"vehicle {i}: PX4 failsafe (offboard setpoints lost?)"
        assert tr.disarmed_at is not None and tr.disarmed_at <= t_exit + 0.5, \
            f"vehicle {i} disarmed at {tr.disarmed_at} (CLI exit {t_exit})"

    # the stream ran until each vehicle was seen out of Offboard (CLI side, from its .tlog)
    for k in range(N):
        recs = _tlog(out / f"mavlink-{k}.tlog")
        sp_t = [t for t, m in recs if m.get_type() == "SET_ATTITUDE_TARGET"
                and m.get_srcSystem() == COMPANION_SYSID]
        left = [t for t, m in recs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == k + 1
                and t > t_sig and (m.custom_mode >> 16) & 0xFF != PX4_MAIN_MODE_OFFBOARD]
        assert left, f"vehicle {k + 1} never reported leaving Offboard"
        # the tick that reads that HEARTBEAT sends no more; the one before it still streamed
        assert sp_t and sp_t[-1] >= left[0] - 0.05, (k, sp_t[-1] - t_sig, left[0] - t_sig)
        window = [t for t in sp_t if t_sig - 0.5 <= t <= left[0]]
        gaps = [b - a for a, b in zip(window, window[1:])]
        assert window and max(gaps, default=0.0) < 0.25, (k, max(gaps, default=None))

    _assert_outputs(out, ExitStatus.INTERRUPTED)


@pytest.mark.timeout(60)
def test_that_an_interrupted_flight_is_not_reported_as_a_completed_mission(interrupted):
    summary = json.loads((interrupted.out / "summary.json").read_text())
    check = next(c for c in summary["checks"] if c["name"] == "mission_completed")
    assert not check["passed"], check
    assert summary["metrics"]["mission_completed"] is False


# --- a vehicle's link goes silent in flight ---------------------------------------------------

@pytest.mark.timeout(60)
@pytest.mark.parametrize("action, px4_params", [
    ("hold", {"COM_OBL_RC_ACT": COM_OBL_RC_ACT_LAND}),   # deployment.md set-up: PX4 lands it
    ("land", {}),                                      # PX4 defaults: offboard loss -> Return
])
def test_that_a_silent_vehicle_is_reported_and_the_others_hold_or_land(tmp_path, action,
                                                                       px4_params):
    mission = _hovering_mission(tmp_path, link_loss_action=action)
    bridge, remote = _bridge(mission, px4_params)
    cli_port3 = free_udp_port()
    out = tmp_path / "out"
    urls = [f"udpin:127.0.0.1:{remote}", f"udpin:127.0.0.1:{remote + 1}",
            f"udpin:127.0.0.1:{cli_port3}"]           # uav3 through the relay
    with UdpRelay(remote + 2, cli_port3) as relay, bridge, BridgeWatcher(bridge) as watcher:
        proc = start_cli(fly_args(mission, urls, out))
        try:
            _wait_airborne(watcher, proc)
            assert relay.forwarded[0] > 100 and relay.forwarded[1] > 100, relay.forwarded
            t_cut = time.time()
            relay.cut()                               # uav3's radio goes silent, both ways
            run = finish_cli(proc, 40)
        finally:
            ensure_stopped(proc)
        # uav3 is out of the companion's reach: PX4's own offboard-loss failsafe brings it
        # down; nothing may be left armed or in the air
        watcher.wait_until(lambda: not any(watcher.armed()), 30, "every vehicle disarmed")
        time.sleep(0.1)
        _assert_all_down_and_disarmed(bridge, watcher)
        traces = watcher.traces

    assert run.returncode == ExitStatus.LINK_LOST.exit_code, run
    first = run.stdout.splitlines()[0]
    assert first.startswith("flight: LINK_LOST: uav3: link silent"), run
    assert "uav1: landed" in run.stdout and "uav2: landed" in run.stdout, run

    # the others were held in place (PX4 Hold) and then landed, or landed at once
    for i in (0, 1):
        after = [(t, m) for t, m in traces[i].modes if t > t_cut]
        modes, t_first = [m for _, m in after], after[0][0]
        expected = ["HOLD", "LAND"] if action == "hold" else ["LAND"]
        assert modes[:len(expected)] == expected, (i, modes)
        assert t_first - t_cut < 2.5, (i, t_first - t_cut)     # link_timeout_s 1 s + margin
        assert not traces[i].failsafe, i
        assert traces[i].disarmed_at is not None
    # uav3 went into PX4's failsafe (no setpoints) and came down on its own
    assert traces[2].failsafe
    assert traces[2].disarmed_at is not None and traces[2].disarmed_at > t_cut
    assert relay.dropped > 0
    _assert_outputs(out, ExitStatus.LINK_LOST)
