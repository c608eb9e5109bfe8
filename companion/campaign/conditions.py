"""The drawn conditions of a campaign flight as plant inputs, shared by both work-item paths.

`companion.campaign.flight.build_fleet` (in-process) and `companion.campaign.sitl_flight`
(`--sitl`: plant configuration keys) build the same wind table, start yaws, weakened rotor
and estimate from an item, so both plants fly the same conditions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def scaled_estimator(kind: str, scale: float, seed: int):
    """Build the item's estimate: ideal, or PX4-EKF-like with every error std x ``scale``."""
    from sim_bridge.autopilot.estimator import EstimatorConfig

    if kind != "ekf":
        return EstimatorConfig(kind="ideal", seed=seed)
    return EstimatorConfig(kind="ekf", seed=seed).scaled(scale)


def wind_table(mission, item: dict[str, Any], horizon_s: float):
    """Tabulate the mission's paper wind x wind_scale + Dryden-like turbulence + gusts."""
    from sim_bridge.dynamics import wind as w

    dt = 0.01
    n = int(math.ceil(horizon_s / dt)) + 2
    cfg = mission.wind.as_config()
    seed = int(item["flight_seed"])
    table = np.zeros((n, 6))
    if cfg["model"] != "none":
        base = w.wind_from_config(cfg)
        for j in range(n):
            f, tau = base.force_torque(j * dt)
            table[j, 0:3] = f
            table[j, 3:6] = tau
        table *= float(item["wind_scale"])
    ts = float(item["turbulence_scale"])
    if ts > 0.0:
        d = w.dryden_like_wind(seed=seed + 1, horizon_s=horizon_s + 1.0, table_dt_s=dt)
        table += ts * d.table[:n]
    gs = float(item["gust_scale"])
    if gs > 0.0:
        g = w.gust_wind(seed=seed + 2, horizon_s=horizon_s + 1.0, table_dt_s=dt)
        table += gs * g.table[:n]
    return w.KernelWind("campaign", w.WIND_TABLE, np.array([dt]), table)


def start_yaws_rad(mission, item: dict[str, Any]) -> np.ndarray:
    """Start yaw of each vehicle [rad; ENU]: the mission's, offset by the item's draw."""
    offs = item["heading_offsets_deg"]
    return np.radians([v.start_yaw_deg + offs[i % len(offs)]
                       for i, v in enumerate(mission.vehicles)])


def motor_efficiency(mission, item: dict[str, Any]) -> np.ndarray:
    """(N, 4) thrust per unit command: 1, but the item's weakened rotor (if any)."""
    eff = np.ones((len(mission.vehicles), 4))
    if float(item.get("rotor_loss", 0.0)) > 0.0:
        eff[int(item["rotor_loss_vehicle"]) % len(mission.vehicles),
            int(item["rotor_loss_motor"])] = 1.0 - float(item["rotor_loss"])
    return eff
