"""A campaign work item flown as `companion fly --sitl --lockstep` (`companion campaign --sitl`).

The plant is `sim_bridge` in its own process, the companion talks MAVLink to it, and the
plant is paced by the companion's setpoints (strict lockstep), so a flight is reproducible
from its item up to the wall-clock parts of the pre-flight.  The drawn conditions reach the
plant as BridgeConfig fields (:func:`plant_fields`): the same mass factor, start headings,
estimate errors, weakened rotor, wind table and setpoint delay that
`companion.campaign.flight.build_fleet` gives the in-process plant.

Wind time origin: the plant's wind table is indexed by plant time, and under ``--sitl`` the
plant runs through boot and the pre-flight before mission time 0 (at
:data:`MISSION_START_PLANT_S`, measured).  The table written for the plant is the in-process
one preceded by that much of its first row, so mission time t sees the wind the in-process
flight sees at t; the row records the plant time mission time 0 really had.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from companion.campaign.conditions import motor_efficiency, start_yaws_rad, wind_table

#: Plant time [s] of mission time 0 under `companion fly --sitl --lockstep`: boot (PX4's
#: ~3 s to STANDBY), arming and the switch to offboard; measured on field160 (the row's
#: ``mission_start_plant_s`` holds each flight's own value; 6.01 s on field160, 2026-12-16).
MISSION_START_PLANT_S = 6.01

#: Plant time after the mission kept in the wind table [s]: NAV_LAND, touchdown, disarm.
_AFTER_MISSION_S = 40.0


def plant_fields(mission, item: dict[str, Any], work_dir: Path,
                 mission_start_plant_s: float = MISSION_START_PLANT_S) -> dict[str, Any]:
    """BridgeConfig fields that give the ``--sitl`` plant the item's drawn conditions.

    Writes the wind table (``wind.npy``) into ``work_dir``.
    """
    limit = item.get("duration_limit_s") or mission.sim.duration_limit_s
    from companion.plan import build_flight_plan

    horizon = min(build_flight_plan(mission).end_s, float(limit)) + _AFTER_MISSION_S
    wind = wind_table(mission, item, horizon)
    dt = float(wind.params[0])
    lead = int(round(mission_start_plant_s / dt))
    table = np.vstack([np.repeat(wind.table[:1], lead, axis=0), wind.table])
    path = Path(work_dir) / "wind.npy"
    np.save(path, table)
    ekf = item["estimator"] == "ekf"
    control_dt = 1.0 / mission.control.rate_hz
    tick_s = 0.005                       # BridgeConfig.tick_s, the plant's autopilot tick
    ticks_per_control = int(round(control_dt / tick_s))
    # whole control ticks, as SetpointDelay rounds in-process
    delay_ticks = int(round(float(item["setpoint_delay_s"]) / control_dt)) * ticks_per_control
    return dict(
        mass_factor=float(item["mass_factor"]),
        start_yaw_rad=tuple(float(v) for v in start_yaws_rad(mission, item)),
        estimator="ekf" if ekf else "ideal",
        estimator_scale=float(item["estimator_scale"]) if ekf else 1.0,
        estimator_seed=int(item["flight_seed"]),
        motor_efficiency=tuple(tuple(float(e) for e in row)
                               for row in motor_efficiency(mission, item)),
        wind=None, wind_table_file=str(path), wind_table_dt_s=dt,
        tick_s=tick_s, setpoint_delay_ticks=delay_ticks)


def fly_sitl(mission, item: dict[str, Any]):
    """Fly the item through MAVLink; return (log arrays, plan, completed, extra row columns).

    The flight's files (tlogs, plant log, wind table) live in a temporary directory, removed
    after a flight that ended as planned and kept (named in the row's ``error``) otherwise.
    """
    from companion.fly import fly_run
    from companion.offboard.runner import ExitStatus
    from companion.options import FlyOptions

    work = Path(tempfile.mkdtemp(prefix=f"campaign-sitl-{item['flight_id']}-"))
    fields = plant_fields(mission, item, work)
    first: list[float] = []

    def note_mission_start(info) -> None:
        if info.mission_t_s is not None and not first:
            first.append(info.t_s - info.mission_t_s)      # lockstep: t_s is plant time

    limit = item.get("duration_limit_s")
    run = fly_run(mission, FlyOptions(sitl=True, lockstep=True, quiet=True, no_plots=True),
                  work, mission_duration_s=float(limit) if limit else None,
                  tick_hook=note_mission_start, plant_fields=fields)
    completed = run.result.status is ExitStatus.COMPLETED
    stats = run.bridge_stats or {}
    plant = stats.get("plant") or {}
    eff = plant.get("motor_efficiency")
    extra: dict[str, Any] = {
        "sitl": True, "sim_time_s": run.result.mission_time_s,
        "mission_start_plant_s": first[0] if first else math.nan,
        "plant_mass_kg": plant.get("mass_kg", math.nan),
        "plant_motor_efficiency_min": float(np.min(eff)) if eff else math.nan,
        "plant_wind_rows": plant.get("wind_table_rows", 0),
        "plant_wind_force_rms_n": plant.get("wind_force_rms_n", math.nan),
        "plant_setpoint_delay_ticks": plant.get("setpoint_delay_ticks", -1),
        "plant_estimator": plant.get("estimator", ""),
        "plant_lockstep_timeouts": stats.get("lockstep_timeouts", -1)}
    if len(run.recorder.log) == 0:
        raise RuntimeError(f"no control tick was flown ({run.result.status.name}: "
                           f"{run.result.message}; files in {work})")
    arrays = run.recorder.log.to_arrays()
    if completed:
        shutil.rmtree(work, ignore_errors=True)
    return arrays, run.plan, completed, extra
