"""``python -m companion.loop_table [MISSION] [--fly]``: field160's numbers for both inner loops.

Prints markdown tables made from runs (nothing typed in):

* ``changes``: in-process runs (`companion sim`) of the mission with each issue-8 guidance change
  taken back, per inner loop, vehicles booting East (the mission) or North (PX4 SIH), so each
  row shows what one change buys;
* ``estimate``: the px4 loop with PX4-EKF-like estimate errors (``--estimator ekf``), with
  each estimate-robustness change (velocity blend, adaptation dead zone) taken back;
* ``flights`` (``--fly``): the mission as is through MAVLink, ``companion fly --sitl
  --lockstep`` (vehicles booting North) per inner loop and estimate, next to ``companion sim``.

docs/paper-notes.md and the README quote its output.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

from companion.mission import load_mission
from companion.report import check_requirements, compute_metrics, mission_info_from_mission

LOOPS = ("px4", "aiftsmc")


def _variants(m):
    g = m.guidance
    north = tuple(dataclasses.replace(v, start_yaw_deg=90.0) for v in m.vehicles)
    return [
        ("this build, boot East (mission)", m),
        ("this build, boot North", dataclasses.replace(m, vehicles=north)),
        ("boot North, no join (followers converge from the ground)", dataclasses.replace(
            m, vehicles=north, guidance=dataclasses.replace(g, join_height_m=0.0,
                                                            join_duration_s=0.01))),
        ("boot North, no join, no vehicle repulsion", dataclasses.replace(
            m, vehicles=north, guidance=dataclasses.replace(
                g, join_height_m=0.0, join_duration_s=0.01, separation_gain_per_m=0.0))),
        ("boot North, APF deflection 1.5 m/s^2, prediction 0.4 s (before)", dataclasses.replace(
            m, vehicles=north, guidance=dataclasses.replace(
                g, max_deflection_accel_m_s2=1.5, prediction_s=0.4))),
    ]


def _estimate_variants(m):
    ekf = dataclasses.replace(m, autopilot=dataclasses.replace(
        m.autopilot, inner_loop="px4", estimator="ekf"))
    c = ekf.control
    no_blend = dataclasses.replace(c, velocity_blend_omega_rad_s=0.0)
    no_dz = dataclasses.replace(c, position=dataclasses.replace(c.position,
                                                                adapt_dead_zone_m_s=0.0))
    neither = dataclasses.replace(no_blend, position=no_dz.position)
    return [
        ("ekf estimate, this build", ekf),
        ("ekf estimate, no velocity blend", dataclasses.replace(ekf, control=no_blend)),
        ("ekf estimate, no adaptation dead zone", dataclasses.replace(ekf, control=no_dz)),
        ("ekf estimate, neither (before)", dataclasses.replace(ekf, control=neither)),
    ]


def _row(metrics, checks) -> dict:
    form = max((s.rms_m for vid in metrics.follower_ids
                for s in metrics.formation[vid].values()), default=math.nan)
    return {
        "checks": f"{sum(c.passed for c in checks)}/{len(checks)}",
        "formation_rms_m": form, "leader_rms_m": metrics.leader_tracking_rms_m,
        "min_sep_m": metrics.min_separation_m, "min_sep_t_s": metrics.min_separation_t_s,
        "clearance_m": min(metrics.min_obstacle_clearance_m.values()),
        "coverage_pct": 100 * metrics.coverage_fraction,
        "tilt_flown_deg": math.degrees(max(metrics.max_tilt_rad.values())),
        "tilt_clamp_s": max(metrics.tilt_clamp_time_s.values(), default=math.nan),
    }


def _sim(m) -> dict:
    from companion.sim.runner import run_sim

    run = run_sim(m)
    info = mission_info_from_mission(m, takeoff_end_s=run.plan.takeoff_end_s,
                                     landing_start_s=run.plan.landing_start_s)
    metrics = compute_metrics(run.log.to_arrays(), info)
    return _row(metrics, check_requirements(metrics))


def _fly(path: Path, loop: str, estimator: str = "ideal") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "companion.cli", "fly", str(path), "--sitl", "--lockstep",
               "--inner-loop", loop, "--estimator", estimator, "--quiet", "--no-plots",
               "--out", tmp]
        subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        s = json.loads((Path(tmp) / "summary.json").read_text())
    m = s["metrics"]
    form = max(ax["rms_m"] for vid in m["follower_ids"] for ax in m["formation"][vid].values())
    return {
        "checks": f"{sum(c['passed'] for c in s['checks'])}/{len(s['checks'])}",
        "formation_rms_m": form, "leader_rms_m": m["leader_tracking_rms_m"],
        "min_sep_m": m["min_separation_m"], "min_sep_t_s": m["min_separation_t_s"],
        "clearance_m": min(m["min_obstacle_clearance_m"].values()),
        "coverage_pct": 100 * m["coverage_fraction"],
        "tilt_flown_deg": math.degrees(max(m["max_tilt_rad"].values())),
        "tilt_clamp_s": max(m["tilt_clamp_time_s"].values()),
    }


_HEAD = ("| inner loop | run | checks | formation RMS (worst axis) | leader RMS | min separation "
         "| obstacle clearance | coverage | flown tilt peak | at tilt clamp |\n"
         "|---|---|---|---|---|---|---|---|---|---|")


def _line(loop: str, name: str, r: dict) -> str:
    return (f"| {loop} | {name} | {r['checks']} | {r['formation_rms_m']:.3f} m | "
            f"{r['leader_rms_m']:.3f} m | {r['min_sep_m']:.2f} m at {r['min_sep_t_s']:.1f} s | "
            f"{r['clearance_m']:.2f} m | {r['coverage_pct']:.2f} % | "
            f"{r['tilt_flown_deg']:.1f}° | {r['tilt_clamp_s']:.2f} s |")


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m companion.loop_table``: print the inner-loop tables (``--fly``: MAVLink)."""
    p = argparse.ArgumentParser(prog="python -m companion.loop_table", description=__doc__)
    p.add_argument("mission", type=Path, nargs="?", default=Path("missions/field160.yaml"))
    p.add_argument("--fly", action="store_true",
                   help="also fly it through MAVLink (--sitl --lockstep) with each loop")
    args = p.parse_args(argv)
    base = load_mission(args.mission)
    print(f"changes ({args.mission}, companion sim in-process):\n")
    print(_HEAD)
    for loop in LOOPS:
        m = dataclasses.replace(base, autopilot=dataclasses.replace(base.autopilot,
                                                                    inner_loop=loop))
        for name, v in _variants(m):
            print(_line(loop, name, _sim(v)), flush=True)
    print(f"\nestimate ({args.mission}, companion sim in-process, px4 loop, boot East):\n")
    print(_HEAD)
    for name, v in _estimate_variants(base):
        print(_line("px4", name, _sim(v)), flush=True)
    if args.fly:
        print(f"\nflights ({args.mission} unchanged):\n")
        print(_HEAD)
        for loop in LOOPS:
            m = dataclasses.replace(base, autopilot=dataclasses.replace(base.autopilot,
                                                                        inner_loop=loop))
            print(_line(loop, "`companion sim`", _sim(m)), flush=True)
            print(_line(loop, "`companion fly --sitl --lockstep` (boot North)",
                        _fly(args.mission, loop)), flush=True)
        ekf = dataclasses.replace(base, autopilot=dataclasses.replace(
            base.autopilot, inner_loop="px4", estimator="ekf"))
        print(_line("px4", "`companion sim --estimator ekf`", _sim(ekf)), flush=True)
        print(_line("px4", "`companion fly --sitl --lockstep --estimator ekf` (boot North)",
                    _fly(args.mission, "px4", "ekf")), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
