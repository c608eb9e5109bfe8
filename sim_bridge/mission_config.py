"""BridgeConfig keyword arguments from a mission YAML (``python -m sim_bridge --mission``)."""

from __future__ import annotations

import math
from pathlib import Path


def boot_yaws_enu_rad(boot_heading: str | float, mission_yaws_deg) -> tuple[float, ...]:
    """Boot yaw of each vehicle [rad; ENU, from East CCW] for a ``--boot-heading`` value.

    ``"north"``: every vehicle faces North (PX4 SIH boots that way, whatever the mission
    says); ``"mission"``: the mission's ``vehicles[].start_yaw_deg`` (ENU, 0 = East);
    a number or numeric string: a compass heading in degrees (0 = North, 90 = East, clockwise),
    the way a vehicle is put down on a field.
    """
    n = len(mission_yaws_deg)
    spec = str(boot_heading).strip().lower()
    if spec == "north":
        return (math.pi / 2,) * n
    if spec == "mission":
        return tuple(math.radians(float(v)) for v in mission_yaws_deg)
    try:
        compass = float(spec)
    except ValueError:
        raise ValueError(f"boot heading: expected north, mission or a compass heading in "
                         f"degrees, got {boot_heading!r}") from None
    if not math.isfinite(compass):
        raise ValueError(f"boot heading: must be finite, got {boot_heading!r}")
    return (math.radians(90.0 - compass),) * n


def bridge_kwargs_from_mission(path: str | Path, boot_heading: str | float = "north") -> dict:
    """Vehicles (count, start points, boot yaw (``boot_yaws_enu_rad``), local origins, sysids,
    ports), home, wind, airframe, inner loop, physics rate and seed of a mission, as ``BridgeConfig`` keyword arguments.

    Raises ``MissionError`` (from the loader) or ``ValueError`` for layouts the bridge cannot
    serve (sysids or ports that are not consecutive).
    """
    from companion.mission import load_mission

    m = load_mission(path)
    vehicles = m.vehicles
    sysids = [v.mavlink.system_id for v in vehicles]
    if sysids != list(range(sysids[0], sysids[0] + len(sysids))):
        raise ValueError("vehicles.*.mavlink.system_id: sim_bridge needs consecutive ids "
                         f"(got {sysids})")
    kw: dict = {
        "n_vehicles": len(vehicles),
        "sysid_base": sysids[0],
        "start_pos_enu_m": tuple(tuple(v.start_enu_m) for v in vehicles),
        "start_yaw_rad": boot_yaws_enu_rad(boot_heading, [v.start_yaw_deg for v in vehicles]),
        "local_origin_enu_m": tuple(tuple(v.origin_enu_m) for v in vehicles),
        "home_lat_deg": m.field.geodetic_origin.lat_deg,
        "home_lon_deg": m.field.geodetic_origin.lon_deg,
        "home_alt_amsl_m": m.field.geodetic_origin.alt_amsl_m,
        "wind": m.wind.as_config(),
        "inner_loop": m.autopilot.inner_loop,
        "estimator": m.autopilot.estimator,
        "physics_rate_hz": m.autopilot.physics_rate_hz,
        "seed": m.sim.seed,
        "vehicle_params": m.vehicle_params(),
    }
    ports = []
    for v in vehicles:
        url = v.mavlink.url
        if url:
            try:
                ports.append(int(url.rsplit(":", 1)[1]))
            except (IndexError, ValueError):
                raise ValueError(f"vehicles.{v.id}.mavlink.url: no port in {url!r}") from None
    if ports and len(ports) == len(vehicles):
        if ports != list(range(ports[0], ports[0] + len(ports))):
            raise ValueError("vehicles.*.mavlink.url: sim_bridge needs consecutive ports "
                             f"(got {ports})")
        kw["remote_base_port"] = ports[0]
    if m.autopilot.hover_thrust is not None:
        kw["params"] = {"MPC_THR_HOVER": m.autopilot.hover_thrust}
    return kw
