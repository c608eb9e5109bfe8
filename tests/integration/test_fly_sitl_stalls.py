"""Tier 3 (MAVLink): `companion fly --sitl` (plant as a child process, VehicleClock) through
stalls: the plant paused for seconds, the companion not reading for seconds (its telemetry
then arrives at once), the companion starved of CPU by a busy thread.  At --speed 1 and 10.

Each flight ends landed and disarmed, completed or with the reason stated; mission time is
held, never flown through; no vehicle is disarmed above the ground (read from the vehicles'
own HEARTBEAT and LOCAL_POSITION_NED in the companion's .tlogs).  Fails on timeout.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from companion.mission import load_mission
from companion.offboard.runner import ExitStatus
from companion.options import FlyOptions

ROOT = Path(__file__).resolve().parents[2]
FIELD160 = ROOT / "missions" / "field160.yaml"
MAV_MODE_FLAG_SAFETY_ARMED = 128
DISTURB_AT_MISSION_S = 5.0          # airborne, under formation control (take-off ~1.5 s)


def _args(speed: float) -> FlyOptions:
    return FlyOptions(sitl=True, sitl_thread=False, lockstep=False, speed=speed, connect=None,
                      setpoint_rate_hz=None, quiet=True, no_plots=True)


def _plant_pid() -> int:
    """The sim_bridge child of this process (``companion fly --sitl`` starts exactly one)."""
    pids = []
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        pids += [int(p) for p in (task / "children").read_text().split()]
    plants = [p for p in pids if b"sim_bridge" in Path(f"/proc/{p}/cmdline").read_bytes()]
    assert len(plants) == 1, plants
    return plants[0]


def _vehicle_record(out: Path) -> list[list[tuple[bool, float]]]:
    """Per vehicle tlog: [(armed, height above the local origin [m])] at every HEARTBEAT."""
    from pymavlink import mavutil

    records = []
    for path in sorted(out.glob("mavlink-*.tlog")):
        conn = mavutil.mavlink_connection(str(path))
        height, rows = 0.0, []
        try:
            while (m := conn.recv_match()) is not None:
                if m.get_srcSystem() >= 250:
                    continue
                if m.get_type() == "LOCAL_POSITION_NED":
                    height = -float(m.z)
                elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    rows.append((bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED), height))
        finally:
            conn.close()
        records.append(rows)
    return records


def _assert_never_disarmed_in_the_air(out: Path) -> None:
    records = _vehicle_record(out)
    assert len(records) == 3
    for i, rows in enumerate(records):
        assert any(armed for armed, _ in rows), f"vehicle {i} never armed"
        assert not rows[-1][0], f"vehicle {i} still armed at the end"
        for (was, _), (now, h) in zip(rows, rows[1:]):
            if was and not now:
                assert h < 0.3, f"vehicle {i} disarmed {h:.2f} m above the ground"
        assert rows[-1][1] < 0.3, f"vehicle {i} ended {rows[-1][1]:.2f} m up"


def _fly(tmp_path: Path, speed: float, hook) -> dict:
    from companion.fly import fly_run

    return fly_run(load_mission(FIELD160), _args(speed), tmp_path / "out",
                   mission_duration_s=12.0, tick_hook=hook)


class _Once:
    """Calls ``action`` once, on the first tick at or after ``DISTURB_AT_MISSION_S``."""

    def __init__(self, action) -> None:
        self.action = action
        self.done_at: float | None = None

    def __call__(self, info) -> None:
        if self.done_at is None and info.mission_t_s is not None \
                and info.mission_t_s >= DISTURB_AT_MISSION_S:
            self.done_at = info.mission_t_s
            self.action()


def _check(run: dict, out: Path, allowed: set[ExitStatus]) -> None:
    result = run.result
    assert result.status in allowed, (result.status, result.message)
    assert result.message, result
    _assert_never_disarmed_in_the_air(out)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_that_a_plant_paused_for_seconds_is_held_through_and_the_flight_ends_on_the_ground(
        tmp_path, speed):
    """SIGSTOP the plant for 3 s of wall time, then SIGCONT: its time stood still, so the
    companion holds the mission (no new vehicle time), finds the link silent (1.5 s of its
    clock) and lands everyone once the plant answers again."""
    def pause() -> None:
        pid = _plant_pid()
        os.kill(pid, signal.SIGSTOP)
        threading.Timer(3.0, os.kill, (pid, signal.SIGCONT)).start()

    hook = _Once(pause)
    run = _fly(tmp_path, speed, hook)
    assert hook.done_at is not None
    result = run.result
    _check(run, tmp_path / "out", {ExitStatus.LINK_LOST})
    assert "link silent" in result.message
    stale = [h for h in result.holds if "no new vehicle time" in h.reason]
    big = max(stale, key=lambda h: h.held_s)
    assert big.mission_t_s == pytest.approx(hook.done_at, abs=0.2), result.holds
    # the mission clock did not run on while the vehicles' time stood still
    assert result.mission_time_s < hook.done_at + 0.5, result.mission_time_s
    assert run.summary["mission_holds"]["count"] >= 1


@pytest.mark.timeout(240)
@pytest.mark.parametrize("speed", [1.0, 10.0])
@pytest.mark.parametrize("stall_wall_s", [0.3, 3.0])
def test_that_a_companion_read_stall_and_its_telemetry_burst_are_held_not_flown_through(
        tmp_path, speed, stall_wall_s):
    """The companion's loop blocks for ``stall_wall_s`` (its telemetry piles up in the socket
    and then arrives at once).  Vehicle time ran on meanwhile: the mission is held, not
    skipped; a short stall completes the mission, a long one is PX4's offboard-loss failsafe
    (1 s without setpoints), which lands the fleet with that reason."""
    hook = _Once(lambda: time.sleep(stall_wall_s))
    run = _fly(tmp_path, speed, hook)
    assert hook.done_at is not None
    result = run.result
    lost_offboard_s = stall_wall_s * speed > 1.0
    # Past 1 s without setpoints PX4 fails safe (here: Return, PX4's default), and the
    # companion lands whoever it finds in trouble when it looks again.
    allowed = {ExitStatus.PX4_FAILSAFE, ExitStatus.SAFETY_LANDED} if lost_offboard_s \
        else {ExitStatus.COMPLETED}
    _check(run, tmp_path / "out", allowed)
    # never flown through: mission time advances at most 5 control periods per logged tick
    t_log = np.unique(run.recorder.log.to_arrays()["t_s"])
    steps = np.diff(t_log[t_log <= hook.done_at + 2.0])     # the controller's own ticks
    assert steps.max() <= 5 * 0.01 + 1e-6, steps.max()
    if not lost_offboard_s:
        # all of the stall is held where it happened (late ticks, then stale telemetry while
        # the buffered burst is read); more only if the loaded machine adds to it.  (Past
        # PX4's failsafe the socket overflows and the landing follows; only the step bound.)
        at_stall = [h for h in result.holds if -0.05 <= h.mission_t_s - hook.done_at <= 0.3]
        held = sum(h.held_s for h in at_stall)
        assert stall_wall_s * speed * 0.8 <= held <= (stall_wall_s + 0.5) * speed, result.holds
    clock = run.summary["vehicle_clock"]
    assert 0.0 < clock["rate"] <= speed, clock       # a loaded plant may run slower
    if not lost_offboard_s:
        assert result.mission_time_s >= 12.0


@pytest.mark.timeout(240)
@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_that_a_cpu_starved_companion_completes_the_flight(tmp_path, speed):
    """A busy Python thread competes for the companion's interpreter for 4 s of wall time
    (GIL starvation, as a busy companion computer): at --speed 1 the flight completes, late
    ticks held rather than skipped; at --speed 10 it ends on the ground with the reason."""
    stop = threading.Event()

    def busy() -> None:
        t_end = time.monotonic() + 4.0
        x = 0
        while time.monotonic() < t_end and not stop.is_set():
            x += 1

    hook = _Once(lambda: threading.Thread(target=busy, daemon=True).start())
    try:
        run = _fly(tmp_path, speed, hook)
    finally:
        stop.set()
    assert hook.done_at is not None
    if speed == 1.0:
        _check(run, tmp_path / "out", {ExitStatus.COMPLETED})
        assert run.result.mission_time_s >= 12.0
        assert run.summary["mission_holds"]["total_s"] < 2.0
    else:
        # 4 s of wall time is 40 s of flight at 10x: a starved companion cannot fly the
        # formation that fast; it must still end it on the ground, saying why
        _check(run, tmp_path / "out", {ExitStatus.COMPLETED, ExitStatus.SAFETY_LANDED,
                                       ExitStatus.PX4_FAILSAFE})
