"""Build the runner's inputs from a :class:`~companion.mission.schema.Mission` (``companion fly``).

Kept apart from :mod:`companion.offboard.runner` so that the runner does not depend on the
mission schema.  Nothing here opens a socket (links open in ``fly``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

from companion.errors import MissionError
from companion.offboard.lifecycle import LifecycleConfig
from companion.offboard.runner import LinkLossAction, RunnerConfig, VehicleEndpoint
from companion.offboard.safety import SafetyLimits
from companion.offboard.state_estimate import FrameMode, GeodeticOrigin, StateEstimator
from companion.transport.link import MavLink


def endpoints_from_mission(mission: Any, connect: Sequence[str] | None = None,
                           tlog_dir: str | Path | None = None,
                           signing_key: Any = None) -> list[VehicleEndpoint]:
    """One endpoint per mission vehicle; vehicles with the same URL share one link.

    ``connect`` (``--connect``, mission order) overrides ``vehicles[i].mavlink.url``; a single
    ``--connect`` is used for every vehicle (one radio / mavlink-router carrying all system ids).
    Each link logs to ``<tlog_dir>/mavlink-<k>.tlog`` and sends the companion's HEARTBEAT at
    ``transport.heartbeat_rate_hz``.  With a ``signing_key``
    (:class:`~companion.transport.signing.SigningKey`) link k signs with link id k + 1 (one
    timestamp clock for all) and verifies what it receives.
    """
    from companion.transport.signing import OutgoingSigner, SignatureVerifier, SigningClock

    clock = SigningClock()
    vehicles = mission.vehicles
    if connect:
        if len(connect) not in (1, len(vehicles)):
            raise MissionError("--connect", f"give 1 or {len(vehicles)} connection strings "
                                            f"(got {len(connect)})")
        urls = list(connect) * len(vehicles) if len(connect) == 1 else list(connect)
    else:
        urls = [v.mavlink.url for v in vehicles]
    links: dict[str, MavLink] = {}
    out = []
    for i, (v, url) in enumerate(zip(vehicles, urls)):
        if not url:
            raise MissionError(f"vehicles[{i}].mavlink.url",
                               "no connection string (set it, or use --connect / --sitl)")
        if url not in links:
            k = len(links)
            tlog = None if tlog_dir is None else Path(tlog_dir) / f"mavlink-{k}.tlog"
            signing: dict[str, Any] = {} if signing_key is None else dict(
                signer=OutgoingSigner(signing_key, k + 1, clock),
                verifier=SignatureVerifier(signing_key))
            links[url] = MavLink(url, tlog_path=tlog,
                                 heartbeat_period_s=1.0 / mission.transport.heartbeat_rate_hz,
                                 **signing)
        out.append(VehicleEndpoint(v.id, v.mavlink.system_id, links[url], v.mavlink.component_id))
    return out


def runner_config_from_mission(mission: Any, setpoint_rate_hz: float | None = None,
                               mission_duration_s: float | None = None) -> RunnerConfig:
    """Runner settings from the mission's ``transport``, ``safety``, ``timing`` and airframe."""
    tr, sf, vm = mission.transport, mission.safety, mission.vehicle_model
    rate = float(setpoint_rate_hz if setpoint_rate_hz is not None else tr.setpoint_rate_hz)
    lc = LifecycleConfig(
        mass_kg=vm.mass_kg, gravity_m_s2=vm.gravity_m_s2, setpoint_rate_hz=rate,
        ack_timeout_s=tr.command_ack_timeout_s, command_retries=tr.command_retries,
        link_timeout_s=sf.link_timeout_s, land_timeout_s=mission.timing.land_timeout_s,
        hover_thrust_override=mission.autopilot.hover_thrust,
        configure_streams=tr.configure_streams, spray=getattr(mission, "spray", None))
    safety = SafetyLimits(
        geofence_enu_m=tuple(tuple(p) for p in mission.field.boundary_enu_m),
        geofence_margin_m=sf.geofence_margin_m, max_altitude_m=sf.max_altitude_m,
        max_tilt_rad=math.radians(sf.max_tilt_deg), min_separation_m=sf.min_separation_m,
        obstacles=tuple(mission.obstacles),
        min_obstacle_clearance_m=sf.min_obstacle_clearance_m)
    return RunnerConfig(lifecycle=lc, safety=safety,
                        link_loss_action=LinkLossAction(sf.link_loss_action),
                        mission_duration_s=mission_duration_s)


def estimators_from_mission(mission: Any, mode: FrameMode | None = None,
                            sysids: dict[str, int] | None = None) -> dict[str, StateEstimator]:
    """Build a :class:`StateEstimator` per vehicle.

    Default mode: GEODETIC against ``field.geodetic_origin`` for every vehicle whose
    ``origin_enu_m`` was defaulted (``origin_from_start``), CONFIGURED with ``origin_enu_m``
    for vehicles that state their local-origin position explicitly.
    """
    g = mission.field.geodetic_origin
    origin = GeodeticOrigin(g.lat_deg, g.lon_deg, g.alt_amsl_m)
    out = {}
    for v in mission.vehicles:
        m = mode or (FrameMode.GEODETIC if v.origin_from_start else FrameMode.CONFIGURED)
        sysid = (sysids or {}).get(v.id, v.mavlink.system_id)
        out[v.id] = StateEstimator(v.id, sysid, mode=m, origin=origin,
                                   origin_enu_m=v.origin_enu_m,
                                   ground_z_enu_m=float(v.start_enu_m[2]),
                                   velocity_blend_omega_rad_s=(
                                       mission.control.velocity_blend_omega_rad_s))
    return out
