"""The one mapping from a mission to the simulated plant (``sim_bridge``).

The plant does not read missions; the companion drives it, and this module is where a
Mission becomes plant configuration: the in-process :class:`~sim_bridge.dynamics.Fleet` of
`companion sim` (:func:`fleet_for`) and the :class:`~sim_bridge.config.BridgeConfig` of
`companion fly --sitl` and `companion sitl-config` (:func:`bridge_config_for`).  Both take the
airframe, wind, inner loop, estimator, physics rate and seed from here, so the two paths fly
the same plant.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from companion.errors import MissionError
from companion.mission.schema import Mission

if TYPE_CHECKING:
    from sim_bridge.config import BridgeConfig
    from sim_bridge.dynamics.quadrotor import Fleet


def inner_loop_for(mission: Mission):
    """Build the autopilot inner loop (`sim_bridge.autopilot.inner_loop.InnerLoopConfig`)."""
    from sim_bridge.autopilot.inner_loop import InnerLoopConfig

    return InnerLoopConfig(**mission.inner_loop_kwargs())


def wind_for(mission: Mission):
    """Build the mission's disturbance model (`sim_bridge.dynamics.wind`)."""
    from sim_bridge.dynamics.wind import wind_from_config

    return wind_from_config(mission.wind.as_config())


def fleet_for(mission: Mission) -> Fleet:
    """Build the in-process plant for all vehicles of the mission (`companion sim`)."""
    from sim_bridge.autopilot.estimator import EstimatorConfig
    from sim_bridge.dynamics.quadrotor import Fleet

    start = np.array([v.start_enu_m for v in mission.vehicles], dtype=float)
    yaw = np.radians([v.start_yaw_deg for v in mission.vehicles])
    return Fleet(mission.vehicle_params(), wind_for(mission), start, yaw,
                 inner_loop_for(mission), mission.autopilot.physics_rate_hz,
                 estimator=EstimatorConfig(kind=mission.autopilot.estimator_kind(),
                                           seed=mission.sim.seed))


def bridge_config_for(mission: Mission, *, boot_heading: str | float = "north",
                      **fields: Any) -> BridgeConfig:
    """Build a `sim_bridge` configuration emulating the mission's vehicles.

    It holds system ids (any order), start points, local origins, geodetic home = the mission's
    origin, airframe, wind, inner loop with the mission's attitude gains (the same InnerLoopConfig
    as :func:`fleet_for`), estimator, physics rate and seed; every vehicle boots with
    ``boot_heading`` (``north``, ``mission`` = ``vehicles[].start_yaw_deg``, or a compass heading in
    degrees).  ``fields``: further BridgeConfig fields (speed, ports, lockstep settings).
    """
    from sim_bridge.config import BridgeConfig, boot_yaws_enu_rad

    vs = mission.vehicles
    o = mission.field.geodetic_origin
    params: dict[str, float] = {}
    if mission.autopilot.hover_thrust is not None:
        params["MPC_THR_HOVER"] = mission.autopilot.hover_thrust
    base: dict[str, Any] = dict(
        n_vehicles=len(vs), sysids=tuple(v.mavlink.system_id for v in vs),
        start_pos_enu_m=tuple(tuple(v.start_enu_m) for v in vs),
        start_yaw_rad=boot_yaws_enu_rad(boot_heading, [v.start_yaw_deg for v in vs]),
        local_origin_enu_m=tuple(tuple(v.origin_enu_m) for v in vs),
        home_lat_deg=o.lat_deg, home_lon_deg=o.lon_deg, home_alt_amsl_m=o.alt_amsl_m,
        physics_rate_hz=mission.autopilot.physics_rate_hz, seed=mission.sim.seed,
        wind=mission.wind.as_config(), inner_loop=mission.autopilot.inner_loop,
        inner_loop_gains={k: v for k, v in mission.inner_loop_kwargs().items() if k != "kind"},
        estimator=mission.autopilot.estimator_kind(), vehicle_params=mission.vehicle_params(),
        params=params)
    base.update(fields)
    return BridgeConfig(**base)


def url_base_port(mission: Mission) -> int | None:
    """Return the first port of the vehicles' ``mavlink.url`` (None when no vehicle has one).

    Every vehicle must have one and they must be consecutive (the plant sends vehicle i to
    base + i).  Raises MissionError naming the key for a layout the plant cannot serve.
    """
    urls = [v.mavlink.url for v in mission.vehicles]
    if not any(urls):
        return None
    ports = []
    for i, url in enumerate(urls):
        try:
            ports.append(int(str(url).rsplit(":", 1)[1]))
        except (IndexError, ValueError):
            raise MissionError(f"vehicles[{i}].mavlink.url",
                               f"the plant needs a port in every url (got {url!r})") from None
    if ports != list(range(ports[0], ports[0] + len(ports))):
        raise MissionError("vehicles[].mavlink.url",
                           f"the plant needs consecutive ports in vehicle order (got {ports})")
    return ports[0]
