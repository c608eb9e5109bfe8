"""`companion fly MISSION --vehicle V --connect URL --peers URL`: the companion of ONE drone.

It flies its own vehicle through the offboard lifecycle (companion.offboard: connect, stream,
Offboard, arm, take off, fly, land) with the runner of the single process, restricted to that
vehicle, and a :class:`~companion.distributed.peer_controller.PeerController` as controller:
`VehiclePilot` from its own estimate and what it hears on ``--peers`` (start protocol, faults:
that module and docs/deployment.md section 8).

Fleet time (the exchange stamps): ``--fleet-clock vehicle`` is the vehicle's own time
(``time_boot_ms``, shared by all vehicles of one sim_bridge plant: what ``--sitl
--distributed`` uses), ``system`` (default) the companion computer's system clock, which must
be GNSS/chrony disciplined on every drone.

Writes to ``--out``: ``log.csv`` (this vehicle's rows, docs/log-format.md, appended every
0.25 s so that a killed companion leaves it), ``vehicle.json``
(how the flight ended, phase history, start and fault events, exchange counters),
``mavlink-0.tlog`` (the autopilot link) and ``peers.tlog`` (the peer link).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.errors import MissionError
from companion.mission.schema import Mission
from companion.report.log import COL, TickLog

FLEET_CLOCKS = ("system", "vehicle")


@dataclass(frozen=True, slots=True)
class VehicleOptions:
    """What `companion fly --vehicle` takes beyond the single process's options."""

    vehicle: str
    connect: str
    peers: str
    fleet_clock: str = "system"
    speed: float | None = None                 # the plant's declared speed (vehicle clock)
    mission_duration_s: float | None = None    # land after this much mission time
    exchange_every: int = 2                    # exchange period in control ticks
    land_after_s: float | None = None          # neighbour fault: land after [s]
    die_at_mission_s: float | None = None      # fault injection: SIGKILL self at [mission s]
    setpoint_rate_hz: float | None = None
    quiet: bool = False


def check_vehicle_options(mission: Mission, vehicle: str | None, connect, peers: str | None,
                          *, sitl: bool, distributed: bool) -> None:
    """Clear errors for a wrong per-vehicle command line (raises MissionError)."""
    ids = [v.id for v in mission.vehicles]
    if vehicle is None:
        if peers is not None:
            raise MissionError("--peers", "needs --vehicle (the drone this companion flies)")
        return
    if vehicle not in ids:
        raise MissionError("--vehicle", f"{vehicle!r} is not in the mission (vehicles: {ids})")
    if sitl or distributed:
        raise MissionError("--vehicle", "flies one drone against its own autopilot: not with "
                                        "--sitl / --distributed (those start the plant and "
                                        "every companion)")
    if peers is None:
        raise MissionError("--peers", f"--vehicle {vehicle} needs --peers URL (the link to the "
                                      "other companions)")
    if not connect or len(connect) != 1:
        raise MissionError("--connect", f"--vehicle {vehicle} needs exactly one --connect URL "
                                        f"(its autopilot; got {len(connect or [])})")


class OwnLogStream:
    """Stream a vehicle's rows of the fleet recorder's log to ``log.csv``.

    Appended every ``every`` ticks: a companion that is killed leaves its log up to a moment before.
    """

    def __init__(self, log: TickLog, vehicle_index: int, vehicle_id: str, path: Path,
                 every: int = 25) -> None:
        self.fleet_log = log
        self.index = vehicle_index
        self.own = TickLog([vehicle_id])
        self.path = path
        self.every = every
        self._taken = 0         # fleet-log rows looked at
        self._written = 0       # own rows in the file
        self._ticks = 0

    def tick(self) -> None:
        """Count a tick; flush every ``every`` ticks."""
        self._ticks += 1
        if self._ticks % self.every == 0:
            self.flush()

    def flush(self) -> None:
        """Append the rows recorded since the last flush."""
        d = self.fleet_log.data[self._taken:]
        self._taken += d.shape[0]
        rows = d[d[:, COL["vehicle"]] == self.index].copy()
        rows[:, COL["vehicle"]] = 0
        if rows.shape[0]:
            self.own.append_rows(rows)
        if rows.shape[0] or self._written == 0:
            self._written = self.own.append_csv(self.path, self._written)


def fly_vehicle(mission: Mission, vo: VehicleOptions, out: Path) -> int:
    """Fly this companion's vehicle; returns the runner's exit status."""
    from companion.distributed.peer_controller import PeerController, wall_fleet_time
    from companion.distributed.peer_link import PeerExchange
    from companion.distributed.vehicle_pilot import DEFAULT_LAND_AFTER_S
    from companion.kernels import warm_up_flight_kernels
    from companion.offboard.runner import fly
    from companion.offboard.wiring import (
        endpoints_from_mission,
        estimators_from_mission,
        runner_config_from_mission,
    )
    from companion.plan import build_flight_plan
    from companion.recording import TickRecorder
    from companion.transport.clock import VehicleClock, WallClock

    if vo.fleet_clock not in FLEET_CLOCKS:
        raise MissionError("--fleet-clock", f"{vo.fleet_clock!r}: one of {list(FLEET_CLOCKS)}")
    out.mkdir(parents=True, exist_ok=True)
    ids = [v.id for v in mission.vehicles]
    leader = next(v.id for v in mission.vehicles if v.role == "leader")
    plan = build_flight_plan(mission)
    warm_up_flight_kernels(mission, plan)
    recorder = TickRecorder(ids, leader, [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m,
                                           o.height_m) for o in mission.obstacles],
                            4.0 * mission.vehicle_model.max_thrust_per_motor_n)
    endpoints = [e for e in endpoints_from_mission(mission, [vo.connect], tlog_dir=out)
                 if e.vehicle_id == vo.vehicle]
    estimators = {vo.vehicle: estimators_from_mission(mission)[vo.vehicle]}
    config = runner_config_from_mission(mission, setpoint_rate_hz=vo.setpoint_rate_hz)
    clock: VehicleClock | WallClock
    if vo.fleet_clock == "vehicle":
        speed = vo.speed if vo.speed is not None and vo.speed > 0 else 1.0
        vclock = VehicleClock(max_rate=speed)
        clock = vclock

        def fleet_time() -> float:
            return vclock.now_s() + vclock.boot_offset_s
    else:
        clock = WallClock()
        fleet_time = wall_fleet_time()
    peers = PeerExchange(mission, vo.vehicle, vo.peers, tlog_path=out / "peers.tlog").connect()
    ctl = PeerController(mission, vo.vehicle, plan, peers, recorder, fleet_time,
                         exchange_every=vo.exchange_every,
                         mission_duration_s=vo.mission_duration_s,
                         land_after_s=(DEFAULT_LAND_AFTER_S if vo.land_after_s is None
                                       else vo.land_after_s),
                         die_at_mission_s=vo.die_at_mission_s)
    if not vo.quiet:
        print(f"{vo.vehicle}: autopilot {vo.connect}, peers {vo.peers}, waits for "
              f"{list(ctl.need_ready)}", file=sys.stderr, flush=True)
    stream = OwnLogStream(recorder.log, ids.index(vo.vehicle), vo.vehicle, out / "log.csv")

    def on_tick(info) -> None:
        ctl.on_tick(info)
        stream.tick()

    wall0 = time.perf_counter()
    try:
        result = fly(endpoints, ctl, estimators, config, clock, is_complete=ctl.is_complete,
                     on_tick=on_tick, start_gate=ctl.start_gate,
                     land_request=ctl.land_request)
    finally:
        peers.close()
        stream.flush()
    wall = time.perf_counter() - wall0
    o = result.vehicles.get(vo.vehicle)
    summary = {
        "vehicle": vo.vehicle, "flight_status": result.status.name,
        "exit_code": result.exit_code, "flight_message": result.message,
        "mission_time_s": ctl.mission_t_s, "wall_time_s": wall,
        "phase": None if o is None else o.phase.value,
        "end_reason": None if o is None else o.end_reason,
        "setpoints_sent": None if o is None else o.setpoints_sent,
        "history": [] if o is None else [list(h) for h in o.history],
        "events": ctl.events, "waits_for": list(ctl.need_ready),
        "runner_holds": [{"mission_t_s": h.mission_t_s, "held_s": h.held_s,
                          "reason": h.reason} for h in result.holds[:50]],
        "exchange": {"decode_errors": peers.decode_errors[:20],
                     "decode_error_count": len(peers.decode_errors),
                     "dropped_reordered": peers.receiver.dropped},
    }
    (out / "vehicle.json").write_text(json.dumps(summary, indent=2, default=_json))
    print(f"{vo.vehicle}: {result.status.name}: {result.message}", flush=True)
    return result.exit_code


def _json(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return str(v)
