"""`companion fly MISSION --sitl --distributed`: one companion *process* per vehicle, as on
real drones (docs/deployment.md section 8).

The real CLI runs as a subprocess: it starts sim_bridge, the peer relay and three
``companion fly --vehicle V`` processes, which exchange their state over MAVLink on loopback
UDP; the merged log is judged with the single process's checks (companion.report), and every
vehicle's end is read from the plant's own telemetry (``mavlink-gcs.tlog``,
companion.report.vehicle_end_states).  The mission is missions/examples/field160_half.yaml,
field160 on half its length (an 8 m x 10 m field, three lanes, one of its trees: ~65 s of
mission), flown at 2x, so that a flight is a minute or two of wall time on a loaded machine.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.report.vehicle_end_states import vehicle_end_states

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 900


@pytest.fixture(scope="module")
def short_field160() -> Path:
    return ROOT / "missions" / "examples" / "field160_half.yaml"


def _command(mission: Path, out: Path, *extra: str, speed: str = "2") -> list[str]:
    return [sys.executable, "-m", "companion.cli", "fly", str(mission), "--sitl",
            "--distributed", "--speed", speed, "--no-plots", "--quiet", "--out", str(out),
            *extra]


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT))


def _fly(mission: Path, out: Path, *extra: str, speed: str = "2"):
    proc = subprocess.run(_command(mission, out, *extra, speed=speed), cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    text = proc.stdout[-4000:] + proc.stderr[-4000:]
    assert (out / "summary.json").exists(), text
    return proc, json.loads((out / "summary.json").read_text()), text


def _events(summary: dict, vid: str, kind: str = "mode") -> list[dict]:
    return [e for e in summary["companions"][vid]["events"] if e["event"] == kind]


def _all_down(out: Path) -> None:
    """Every vehicle disarmed on the ground at the end, none disarmed in the air, as the
    plant's own telemetry says; and each companion's own tlog is there."""
    ends = vehicle_end_states(out)          # mavlink-gcs.tlog: all three vehicles
    assert ends.vehicles == 3 and ends.ever_armed, ends
    assert ends.safe, ends.detail
    for vid in ("uav1", "uav2", "uav3"):
        assert (out / vid / "mavlink-0.tlog").stat().st_size > 0


def test_three_companion_processes_fly_field160(short_field160, tmp_path):
    out = tmp_path / "fly"
    proc, summary, text = _fly(short_field160, out)
    assert proc.returncode == 0, text
    assert summary["distributed"] and summary["flight_status"] == "COMPLETED"
    failed = [c for c in summary["checks"] if not c["passed"]]
    assert not failed, failed
    assert len(summary["checks"]) >= 18
    for vid in ("uav1", "uav2", "uav3"):
        c = summary["companions"][vid]
        assert c["flight_status"] == "COMPLETED", c
        assert c["exchange"]["decode_error_count"] == 0
        assert _events(summary, vid, "start"), c
    _all_down(out)


def test_uav3_peer_link_dropped_2s_and_restored(short_field160, tmp_path):
    # real time and 30 s of mission: a companion starved for COM_OF_LOSS_T of plant time
    # (0.5 s of wall time at 2x on a loaded machine) would be taken out of Offboard by PX4
    out = tmp_path / "drop"
    proc, summary, text = _fly(short_field160, out, "--peer-drop", "uav3@8-10",
                               "--mission-duration-s", "30", speed="1")
    assert proc.returncode in (0, 1), text          # completed (checks judged below)
    assert summary["relay"]["dropped_fault"] > 0
    modes = _events(summary, "uav3")
    holds = [e for e in modes if e["mode"] == "hold" and 8.0 <= e["mission_t_s"] <= 10.0]
    assert holds, modes                      # uav3 held its slot while cut off ...
    back = [e for e in modes if e["mode"] == "ok" and e["mission_t_s"] >= 10.0]
    assert back and back[0]["mission_t_s"] < 10.6, modes        # ... and came back
    assert not [e for e in modes if e["mode"] == "land"], modes  # 2 s < land_after_s (5 s)
    for vid in ("uav1", "uav2", "uav3"):
        assert summary["companions"][vid]["flight_status"] == "COMPLETED"
    # separation kept (and clearance, tilt, thrust): every check but the two a 30 s flight
    # cannot pass (field not covered, mission not flown to its end) and the formation RMS,
    # which over 30 s includes the 2 s of hold (measured 0.117 m for uav3 y; 0.081 m over the
    # whole 65 s flight); the formation recovered: uav3's slot error after the restore
    failed = [c for c in summary["checks"] if not c["passed"]
              and c["name"] not in ("coverage", "mission_completed")
              and not c["name"].startswith("formation_rms")]
    assert not failed, failed
    assert _slot_error_m(out, "uav3", 14.0, 28.0) < 0.15
    _all_down(out)


@pytest.mark.parametrize("kill_s", [8.0, 15.0])
def test_uav2_companion_killed_the_fleet_holds_the_plan_then_lands(short_field160, tmp_path,
                                                                    kill_s):
    # 8 s: the leader flies to the first lane's start across uav2's slot (before the plan
    # hold it flew on and passed the landing uav2 at 0.57 m); 15 s: on the first lane
    out = tmp_path / "kill"
    proc, summary, text = _fly(short_field160, out, "--kill-companion", f"uav2@{kill_s:g}",
                               "--land-after-s", "2", speed="1")
    assert proc.returncode == 17, text                    # a companion died: INTERNAL_ERROR
    assert "companion of uav2 died (killed by SIGKILL)" in proc.stderr
    assert summary["companions"]["uav2"]["died"] == "killed by SIGKILL"
    # uav3 listens to uav2: hold slot on its silence, land 2 s later -- by its own neighbour
    # fault or by the leader's "land all", whichever comes first (both fire land_after_s after
    # the silence began, within a tick or two of each other)
    modes = _events(summary, "uav3")
    hold = next(e for e in modes if e["mode"] == "hold" and e["mission_t_s"] >= kill_s)
    land = next(e for e in summary["companions"]["uav3"]["events"]
                if (e["event"] == "mode" and e["mode"] == "land")
                or e["event"] == "land_all_received")
    assert hold["stale"] == ["uav2"] and hold["mission_t_s"] < kill_s + 0.6, modes
    assert 1.9 <= land["mission_t_s"] - hold["mission_t_s"] <= 2.2, modes
    assert summary["companions"]["uav3"]["flight_status"] == "LINK_LOST"
    # the leader hears uav2 fall silent and holds the fleet's plan; uav3 follows its hold;
    # the hold lasts land_after_s, so the leader lands and sends "land all"
    lead = _events(summary, "uav1", "plan_hold")
    assert lead and kill_s <= lead[0]["mission_t_s"] < kill_s + 0.6, lead
    assert lead[0]["why"] == "vehicle(s) ['uav2'] silent"
    lead_land = _events(summary, "uav1", "plan_hold_land")
    assert lead_land and 1.9 <= lead_land[0]["mission_t_s"] - lead[0]["mission_t_s"] <= 2.2
    assert _events(summary, "uav1", "land_all_sent")
    assert summary["companions"]["uav1"]["flight_status"] == "LINK_LOST"
    follow = _events(summary, "uav3", "plan_hold")
    assert follow and follow[0]["mission_t_s"] - lead[0]["mission_t_s"] < 0.3, follow
    # nobody came closer than the mission's separation limit: in the merged log (uav2's rows
    # end when it died) and in the plant's own 5 Hz positions to the end (uav2 landing under
    # PX4 included; the fleet hovers or descends in place, so the 0.2 s between samples of
    # different vehicles costs little)
    checks = {c["name"]: c for c in summary["checks"]}
    assert checks["min_separation"]["passed"], checks["min_separation"]
    assert _plant_min_separation(out / "mavlink-gcs.tlog", short_field160) >= 0.7
    _all_down(out)                          # uav2 landed by its PX4 (offboard loss: Land)


def test_ctrl_c_lands_every_vehicle(short_field160, tmp_path):
    out = tmp_path / "sigint"
    proc = subprocess.Popen(_command(short_field160, out), cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not _airborne(out / "mavlink-gcs.tlog"):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the vehicles never took off"
            time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 10, stdout[-3000:] + stderr[-3000:]     # INTERRUPTED
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted_by"] == "SIGINT"
    for vid in ("uav1", "uav2", "uav3"):
        assert summary["companions"][vid]["flight_status"] == "INTERRUPTED"
    _all_down(out)


def _airborne(tlog: Path, height_m: float = 1.0) -> bool:
    """All three vehicles above ``height_m`` in the plant's telemetry so far."""
    if not tlog.exists():
        return False
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    up: dict[int, float] = {}
    try:
        while (m := conn.recv_match(type="LOCAL_POSITION_NED")) is not None:
            up[m.get_srcSystem()] = -float(m.z)
    finally:
        conn.close()
    return len(up) == 3 and all(h > height_m for h in up.values())


def _plant_min_separation(tlog: Path, mission_path: Path) -> float:
    """Closest approach of any two vehicles in the plant's GLOBAL_POSITION_INT stream (each
    vehicle's latest sample), as 3-D distance in the mission's ENU frame."""
    import numpy as np
    import pymap3d
    from pymavlink import mavutil

    from companion.mission import load_mission

    g = load_mission(mission_path).field.geodetic_origin
    latest: dict[int, np.ndarray] = {}
    best = float("inf")
    conn = mavutil.mavlink_connection(str(tlog))
    try:
        while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            e, n, _ = pymap3d.geodetic2enu(m.lat * 1e-7, m.lon * 1e-7, g.alt_amsl_m,
                                           g.lat_deg, g.lon_deg, g.alt_amsl_m)
            latest[m.get_srcSystem()] = np.array([e, n, m.relative_alt * 1e-3])
            if len(latest) == 3:
                p = list(latest.values())
                best = min(best, *(float(np.linalg.norm(p[i] - p[j]))
                                   for i in range(3) for j in range(i + 1, 3)))
    finally:
        conn.close()
    return best


def _slot_error_m(out: Path, vid: str, t0: float, t1: float) -> float:
    """Largest |pos - pos_leader - offset| of ``vid`` in [t0, t1) of the merged log [m]."""
    import numpy as np

    from companion.report import TickLog
    from companion.report.metrics import align_fleet

    ids = ("uav1", "uav2", "uav3")
    al = align_fleet(TickLog.from_csv(out / "log.csv").to_arrays(), ids)
    off = {"uav2": (0.0, -1.0, 0.0), "uav3": (0.0, 1.0, 0.0)}[vid]
    w = (al.t_s >= t0) & (al.t_s < t1)
    e = al.pos_enu_m[w, ids.index(vid)] - al.pos_enu_m[w, 0] - np.asarray(off)
    return float(np.max(np.linalg.norm(e, axis=1)))
