"""One campaign flight: a work item dict -> one result row (parameters + every metric).

Runs in a Dask worker (or in-process): imports only what a flight needs, deterministic from
the item.  The controllers' mission is the campaign's mission with ``control.law`` set; the
plant is built here from the drawn conditions (`run_sim(..., fleet=...)`; with ``sitl`` the
same conditions go to a `companion fly --sitl --lockstep` plant: `sitl_flight`): the
controllers keep the mission's vehicle model, so a heavier or lighter plant is a model mismatch.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from companion.campaign.conditions import (
    motor_efficiency,
    scaled_estimator,
    start_yaws_rad,
    wind_table,
)

# Every check of `check_requirements` whose failure means an unsafe or unfinished flight,
# not only a missed accuracy goal.
SAFETY_CHECKS = ("mission_completed", "min_separation", "obstacle_clearance", "nan_columns",
                 "max_tilt", "max_motor_thrust")


def build_fleet(mission, item: dict[str, Any], horizon_s: float):
    """Build the plant of one campaign flight: the mission's fleet under the item's conditions.

    The item scales mass, offsets the start headings, picks the estimator, may weaken one rotor
    and sets the wind table up to ``horizon_s`` [s].
    """
    from companion.plant import inner_loop_for
    from sim_bridge.dynamics.quadrotor import Fleet

    params = mission.vehicle_params()
    params = dataclasses.replace(params, mass_kg=params.mass_kg * float(item["mass_factor"]))
    start = np.array([v.start_enu_m for v in mission.vehicles], dtype=float)
    est = scaled_estimator(item["estimator"], float(item["estimator_scale"]),
                            int(item["flight_seed"]))
    return Fleet(params, wind_table(mission, item, horizon_s), start,
                 start_yaws_rad(mission, item), inner_loop_for(mission),
                 mission.autopilot.physics_rate_hz, estimator=est,
                 motor_efficiency=motor_efficiency(mission, item))


def run_flight(item: dict[str, Any]) -> dict[str, Any]:
    """Fly one work item; never raises for a flight that goes wrong (the row says why)."""
    from companion.mission.load import load_mission
    from companion.plan import build_flight_plan
    from companion.report import check_requirements, compute_metrics, mission_info_from_mission
    from companion.sim.runner import run_sim

    wall0 = time.perf_counter()
    m0 = load_mission(item["mission_path"])
    sim = m0.sim
    if item.get("duration_limit_s"):
        sim = dataclasses.replace(sim, duration_limit_s=float(item["duration_limit_s"]))
    mission = dataclasses.replace(m0, sim=sim,
                                  control=dataclasses.replace(m0.control, law=item["controller"]))
    row: dict[str, Any] = {k: v for k, v in item.items()
                           if k not in ("mission_path", "heading_offsets_deg")}
    row["heading_spread_deg"] = float(max(abs(v) for v in
                                          item["heading_offsets_deg"][:len(mission.vehicles)]))
    hit = mission.vehicles[int(item["rotor_loss_vehicle"]) % len(mission.vehicles)]
    lossy = float(item["rotor_loss"]) > 0.0
    row["rotor_loss_vehicle"] = hit.id if lossy else ""
    # 1..4 in the plant's motor order; 0: no rotor lost thrust
    row["rotor_loss_motor"] = int(item["rotor_loss_motor"]) + 1 if lossy else 0
    try:
        if item.get("sitl"):
            from companion.campaign.sitl_flight import fly_sitl

            arrays, plan, completed, extra = fly_sitl(mission, item)
        else:
            plan = build_flight_plan(mission)
            horizon = min(plan.end_s + 10.0, sim.duration_limit_s + 10.0)
            run = run_sim(mission, fleet=build_fleet(mission, item, horizon),
                          setpoint_delay_s=float(item["setpoint_delay_s"]))
            arrays, completed, extra = run.log.to_arrays(), None, {"sim_time_s": run.sim_time_s}
        info = mission_info_from_mission(mission, takeoff_end_s=plan.takeoff_end_s,
                                         landing_start_s=plan.landing_start_s)
        metrics = compute_metrics(arrays, info)
        if completed is not None:       # a MAVLink flight that did not end as planned
            metrics = dataclasses.replace(
                metrics, mission_completed=metrics.mission_completed and completed)
        checks = check_requirements(metrics)
        row.update(_metric_columns(metrics, checks))
        row.update(extra)
        row["error"] = ""
    except Exception as exc:            # a flight that cannot go on is a failed flight
        row.update(all_passed=False, safety_failed=True, checks_passed=0, n_checks=0,
                   failed_checks="exception", error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - wall0
    return row


def _metric_columns(m, checks) -> dict[str, Any]:
    failed = [c.name for c in checks if not c.passed]
    fol = m.follower_ids
    form = [m.formation[v][a].rms_m for v in fol for a in ("x", "y", "z")]
    return dict(
        all_passed=not failed,
        safety_failed=any(name.split("[")[0] in SAFETY_CHECKS for name in failed),
        checks_passed=len(checks) - len(failed), n_checks=len(checks),
        failed_checks=";".join(failed),
        mission_completed=bool(m.mission_completed),
        formation_rms_worst_m=max(form) if form else math.nan,
        formation_rms_mean_m=float(np.mean(form)) if form else math.nan,
        leader_rms_m=m.leader_tracking_rms_m, leader_max_m=m.leader_tracking_max_m,
        min_separation_m=m.min_separation_m,
        min_clearance_m=min(m.min_obstacle_clearance_m.values(), default=math.nan),
        coverage_pct=100.0 * m.coverage_fraction,
        max_tilt_deg=math.degrees(max(m.max_tilt_rad.values(), default=math.nan)),
        tilt_clamp_time_s=max(m.tilt_clamp_time_s.values(), default=0.0),
        max_motor_thrust_n=max(m.max_motor_thrust_n.values(), default=math.nan),
        thrust_saturation_time_s=max(m.thrust_saturation_time_s.values(), default=0.0))
