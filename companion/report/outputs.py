"""The files of a run: ``log.csv``, ``summary.json`` and the plots (`companion sim` and `fly`)."""

from __future__ import annotations

import json
from pathlib import Path

from companion.mission.schema import Mission


def write_outputs(out: Path, log, mission: Mission, plan, extra: dict, *, plots: bool,
                  completed: bool | None = None):
    """log.csv, summary.json and the plots; returns (metrics, checks, plot paths).

    ``completed``: how the flight itself ended, when the caller knows (MAVLink runs): a flight
    that was interrupted or lost a vehicle is not a completed mission even if the log ends with
    every vehicle landed.
    """
    import dataclasses

    from companion.report import check_requirements, compute_metrics, mission_info_from_mission
    from companion.report.plots import write_all_plots

    info = mission_info_from_mission(mission, takeoff_end_s=plan.takeoff_end_s,
                                     landing_start_s=plan.landing_start_s)
    arrays = log.to_arrays()
    metrics = compute_metrics(arrays, info)
    if completed is not None:
        metrics = dataclasses.replace(metrics,
                                      mission_completed=metrics.mission_completed and completed)
    checks = check_requirements(metrics, spray_gated=info.spray_gated,
                                has_holes=bool(info.holes_enu_m))
    log.to_csv(out / "log.csv")
    summary = {"mission": mission.name, **extra, "metrics": metrics.to_dict(),
               "checks": [{"name": c.name, "value": c.value, "limit": c.limit,
                           "passed": bool(c.passed)} for c in checks],
               "all_passed": all(c.passed for c in checks)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    paths = write_all_plots(arrays, info, out) if plots else []
    return metrics, checks, paths


def _json_default(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)
