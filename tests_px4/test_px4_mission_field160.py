"""Real PX4 SIH, three vehicles: ``companion fly missions/field160.yaml``, unchanged.

Three SIH instances set up as the paper's F450 (F450_SIH_PARAMS by PARAM_SET before arming),
homes at field160's start positions, each booting facing North; then the plain CLI on the
mission's own URLs (udpin 14540..14542).  The same with SIH's default airframe (no PARAM_SET)
and ``missions/examples/field160_sih_default.yaml`` (field160 with a matching
``vehicle_model``, and the paper's wind accelerations).  One flight per airframe, judged by
two tests:

* ``test_field160_on_px4_ends_safely_and_records_its_metrics`` -- the safety baseline: the
  process exits by itself with a documented status, writes summary.json, and afterwards no
  vehicle is armed, nor in Offboard in a state PX4 would arm (seen on the vehicles' own
  HEARTBEATs; a vehicle landed from Offboard shows Offboard again once disarmed -- PX4's
  user-intended mode -- with system_status UNINIT).  The metrics and console are kept in
  ``runs/px4-sitl/field160/`` (``--px4-results``).
* ``test_field160_on_px4_passes_every_check`` -- strict: COMPLETED and every requirement check
  of summary.json passes (failed at f27ef4f: safety landing at 1.8 s; at 7fbfab1: safety
  landings at 20-55 s; passes since the estimate-robustness changes, docs/paper-notes.md).
  ``-k f450`` or ``-k sih_default`` picks one airframe.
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

from px4sitl import (MAV_STATE_ACTIVE, MAV_STATE_STANDBY, F450_SIH_PARAMS, Px4Fleet,
                     heartbeat_armed, heartbeat_offboard, home_from_enu)

ROOT = Path(__file__).resolve().parents[1]
FIELD160 = ROOT / "missions" / "field160.yaml"
SIH_DEFAULT = ROOT / "missions" / "examples" / "field160_sih_default.yaml"
# (results name, mission, SIH parameters PARAM_SET before arming: None = SIH's defaults)
AIRFRAMES = {"f450": ("field160", FIELD160, F450_SIH_PARAMS),
             "sih_default": ("field160_sih_default", SIH_DEFAULT, None)}
# 1: the flight completed but a requirement check failed (companion.fly.fly_mission)
DOCUMENTED_EXITS = {0: "COMPLETED", 1: "COMPLETED", 10: "INTERRUPTED", 11: "PREFLIGHT_FAILED", 12: "REJECTED",
                    13: "LINK_LOST", 14: "PX4_FAILSAFE", 15: "SAFETY_LANDED",
                    16: "LAND_TIMEOUT"}          # 17 INTERNAL_ERROR is not a safe ending
FLY_TIMEOUT_S = 420.0


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


@pytest.fixture(scope="module", params=list(AIRFRAMES))
def field160_on_px4(request, px4_build, px4_results):
    """Fly field160 once against 3 fresh PX4 SIH instances; everything the tests judge."""
    from companion.mission import load_mission

    name, mission_path, sih_params = AIRFRAMES[request.param]
    mission = load_mission(mission_path)
    o = mission.field.geodetic_origin
    homes = []
    for v in mission.vehicles:
        lat, lon = home_from_enu(o.lat_deg, o.lon_deg, float(v.start_enu_m[0]),
                                 float(v.start_enu_m[1]))
        homes.append((lat, lon, o.alt_amsl_m))
    sysids = [v.mavlink.system_id for v in mission.vehicles]
    assert sysids == list(range(1, len(sysids) + 1)), \
        f"PX4 instance i has MAV_SYS_ID i+1; field160 has system ids {sysids}"
    results = px4_results / name
    out = results / "out"
    if out.exists():
        for p in out.iterdir():
            if p.is_file():
                p.unlink()
    fleet = Px4Fleet(px4_build, homes, keep_dir=results)
    proc = None
    try:
        fleet.start()
        fleet.prepare(sih_params)
        cmd = [sys.executable, "-m", "companion.cli", "fly", str(mission_path), "--out", str(out),
               "--quiet", "--no-plots"]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            stdout, stderr = proc.communicate(timeout=FLY_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)         # the companion lands what is flying
            try:
                stdout, stderr = proc.communicate(timeout=90)
            except subprocess.TimeoutExpired:
                proc.kill()
                stdout, stderr = proc.communicate()
            pytest.fail(f"companion fly did not exit within {FLY_TIMEOUT_S:g} s\n"
                        f"{stdout[-3000:]}\n{stderr[-3000:]}", pytrace=False)
        wall_s = time.monotonic() - t0
        heartbeats = fleet.observe(3.0)
        (results / "stdout.txt").write_text(stdout)
        (results / "stderr.txt").write_text(stderr)
        summary_path = out / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
        if summary is not None:
            (results / "summary.json").write_text(json.dumps(summary, indent=1))
        run = dict(returncode=proc.returncode, stdout=stdout, stderr=stderr, wall_s=wall_s,
                   summary=summary, heartbeats=heartbeats, out=out,
                   ready_s=[i.t_ready_s for i in fleet.instances],
                   commit=_git("rev-parse", "--short", "HEAD"),
                   dirty=bool(_git("status", "--porcelain", "--untracked-files=no")))
        (results / "run.json").write_text(json.dumps(dict(
            returncode=proc.returncode, wall_s=wall_s, commit=run["commit"],
            worktree_dirty=run["dirty"], px4_build=str(px4_build),
            px4_ready_after_s=run["ready_s"], sih_params=sih_params or "SIH defaults",
            homes_lat_lon_alt=homes,
            after_exit=[None if hb is None else dict(
                base_mode=hb.base_mode, custom_mode=hb.custom_mode,
                system_status=hb.system_status, armed=heartbeat_armed(hb),
                offboard=heartbeat_offboard(hb)) for hb in heartbeats]), indent=1))
        yield run
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        problems = fleet.stop()
        assert not problems, problems


def _context(run: dict) -> str:
    return (f"exit {run['returncode']} after {run['wall_s']:.1f} s (commit {run['commit']}"
            f"{', dirty tree' if run['dirty'] else ''})\n--- stdout\n{run['stdout'][-3500:]}"
            f"\n--- stderr\n{run['stderr'][-2500:]}")


@pytest.mark.timeout(600)
def test_field160_on_px4_ends_safely_and_records_its_metrics(field160_on_px4, record_property):
    run = field160_on_px4
    rc = run["returncode"]
    assert rc in DOCUMENTED_EXITS, f"undocumented / internal-error exit; {_context(run)}"
    summary = run["summary"]
    assert summary is not None, f"no summary.json written; {_context(run)}"
    assert summary["flight_status"] == DOCUMENTED_EXITS[rc], _context(run)
    assert "requirements:" in run["stdout"], _context(run)
    # nothing left armed, nor armed in Offboard, on the vehicles themselves
    for i, hb in enumerate(run["heartbeats"]):
        assert hb is not None, f"PX4 instance {i} sent no HEARTBEAT after the flight"
        assert not heartbeat_armed(hb), \
            f"uav{i + 1} still armed after exit (mode {hb.custom_mode:#010x}); {_context(run)}"
        # PX4 goes back to the user-intended mode after an auto-disarm, so a vehicle the
        # companion landed from Offboard may show Offboard again -- disarmed, system_status
        # UNINIT, and PX4 denies arming there without a setpoint stream (as recorded on PX4
        # SITL).  What must not be left: Offboard in a state PX4 would arm or fly.
        if heartbeat_offboard(hb):
            assert hb.system_status not in (MAV_STATE_STANDBY, MAV_STATE_ACTIVE), \
                (f"uav{i + 1} left in Offboard with system_status {hb.system_status} "
                 f"(ready / active); {_context(run)}")
    # record the baseline
    m = summary["metrics"]
    checks = summary["checks"]
    passed = sum(1 for c in checks if c["passed"])
    record_property("flight_status", summary["flight_status"])
    record_property("checks_passed", f"{passed}/{len(checks)}")
    for key in ("mission_time_s", "t_airborne_s", "min_separation_m", "min_separation_t_s",
                "coverage_fraction", "leader_tracking_rms_m"):
        record_property(key, m.get(key))
    offboard_after = [heartbeat_offboard(hb) for hb in run["heartbeats"]]
    print(f"\nfield160 on PX4 SIH: exit {rc} {summary['flight_status']} "
          f"({summary.get('flight_message')}); checks {passed}/{len(checks)}; "
          f"mission time {m.get('mission_time_s')}; airborne at {m.get('t_airborne_s')}; "
          f"min separation {m.get('min_separation_m')} m {m.get('min_separation_pair')} at "
          f"{m.get('min_separation_t_s')} s; coverage {m.get('coverage_fraction')}; "
          f"disarmed Offboard (PX4's intended mode) after exit: {offboard_after}; "
          f"wall {run['wall_s']:.1f} s")


@pytest.mark.timeout(600)
def test_field160_on_px4_passes_every_check(field160_on_px4):
    """Strict: COMPLETED, exit 0 and every requirement check passed."""
    run = field160_on_px4
    summary = run["summary"]
    assert summary is not None, f"no summary.json written; {_context(run)}"
    failed = [f"{c['name']}: {c.get('value')} (limit {c.get('limit')})"
              for c in summary["checks"] if not c["passed"]]
    assert run["returncode"] == 0 and summary["flight_status"] == "COMPLETED" and not failed, \
        (f"{summary['flight_status']}: {summary.get('flight_message')}; failed checks: "
         f"{failed}; {_context(run)}")
