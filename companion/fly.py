"""`companion fly`: the mission through MAVLink, against PX4 (SITL or hardware) or `--sitl`.

The FormationPilot of `companion sim` is the controller of the offboard fleet runner; with
``--sitl`` the built-in `sim_bridge` plant is started in-process on free UDP ports for the
mission's vehicles (same airframe, wind and inner loop as `companion sim`) and stopped after.
"""

from __future__ import annotations

import math
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from companion.formation.agent import AgentState
from companion.mission.schema import Mission
from companion.pilot import FormationPilot
from companion.plan import build_flight_plan
from companion.recording import TickRecorder


def sitl_bridge_config(mission: Mission, speed: float, local_base: int, remote_base: int):
    """A `sim_bridge` configuration that emulates the mission's vehicles (sysids, starts,
    geodetic home = mission origin, wind, inner loop)."""
    from sim_bridge.config import BridgeConfig

    sysids = [v.mavlink.system_id for v in mission.vehicles]
    if sysids != list(range(sysids[0], sysids[0] + len(sysids))):
        raise ValueError("--sitl needs consecutive system ids in mission order "
                         f"(got {sysids})")
    o = mission.field.geodetic_origin
    return BridgeConfig(
        n_vehicles=len(mission.vehicles), speed=speed, local_base_port=local_base,
        remote_base_port=remote_base, remote_host="127.0.0.1", bind_host="127.0.0.1",
        gcs_remote_port=None, sysid_base=sysids[0],
        start_pos_enu_m=tuple(tuple(v.start_enu_m) for v in mission.vehicles),
        start_yaw_rad=tuple(math.radians(v.start_yaw_deg) for v in mission.vehicles),
        home_lat_deg=o.lat_deg, home_lon_deg=o.lon_deg, home_alt_amsl_m=o.alt_amsl_m,
        physics_rate_hz=mission.autopilot.physics_rate_hz, seed=mission.sim.seed,
        wind=mission.wind.as_config(), inner_loop=mission.autopilot.inner_loop)


def _free_port_blocks(n: int) -> tuple[int, int]:
    from sim_bridge.config import free_udp_port_block

    a = free_udp_port_block(n, start=21000)
    b = free_udp_port_block(n, start=a + n + 10)
    return a, b


class _FlyController:
    """Adapts the FormationPilot to the runner's controller_step and records every tick."""

    def __init__(self, mission: Mission, plan, recorder: TickRecorder) -> None:
        self.pilot = FormationPilot(mission, plan)
        self.plan = plan
        self.recorder = recorder
        self.ids = self.pilot.vehicle_ids
        self._last: dict[str, AgentState] = {}
        self._started = False
        self._done = False
        self.last_t_s = 0.0

    def _tick(self, t_s: float, states, phase: str | None):
        for vid, s in states.items():
            self._last[vid] = AgentState(t_s, s.pos_enu_m.tolist(), s.vel_enu_m_s.tolist(),
                                         s.euler_rad.tolist())
        if len(self._last) < len(self.ids):
            return None
        agent_states = {vid: self._last[vid] for vid in self.ids}
        if not self._started:
            self.pilot.reset(t_s, agent_states)
            self._started = True
        outs = self.pilot.step(t_s, agent_states)
        self.last_t_s = t_s
        rows = np.array([[*a.pos_enu_m, *a.vel_enu_m_s, *a.euler_rad]
                         for a in agent_states.values()])
        self.recorder.record(t_s, phase or self.plan.phase(t_s),
                             phase is None and self.plan.spraying(t_s), rows, outs)
        return outs

    def __call__(self, t_s: float, states):
        outs = self._tick(t_s, states, None)
        if outs is None:
            return {}
        return {vid: (o.command.thrust_n, np.asarray(o.command.euler_d_rad))
                for vid, o in outs.items()}

    def after_controller(self, info) -> None:
        """Ticks after the controller handed over to PX4 (Land): keep the log going, with
        the plan's landing reference, until every vehicle is landed."""
        from companion.offboard.lifecycle import Phase

        t = info.mission_t_s
        if t is None or not self._started or t <= self.last_t_s or self._done:
            return
        phases = set(info.phases.values())
        if phases <= {Phase.LANDED, Phase.ABORTED}:
            self._tick(t, info.states, "landed")
            self._done = True
        elif phases & {Phase.LANDING, Phase.LANDED}:
            self._tick(t, info.states, "landing")


def fly_mission(mission: Mission, args, out: Path) -> int:
    """Run `companion fly`; returns the process exit status."""
    from companion.commands import write_outputs
    from companion.offboard.runner import fly
    from companion.offboard.wiring import (
        endpoints_from_mission, estimators_from_mission, runner_config_from_mission)
    from companion.report.console import SimProgress, print_metrics_table
    from companion.transport.clock import VehicleClock, WallClock

    plan = build_flight_plan(mission)
    ids = [v.id for v in mission.vehicles]
    leader = next(v.id for v in mission.vehicles if v.role == "leader")
    recorder = TickRecorder(ids, leader, [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m)
                                          for o in mission.obstacles],
                            4.0 * mission.vehicle_model.max_thrust_per_motor_n)
    controller = _FlyController(mission, plan, recorder)
    connect = args.connect
    with ExitStack() as stack:
        if args.sitl:
            from sim_bridge.bridge import SimBridge

            local, remote = _free_port_blocks(len(ids))
            bridge = stack.enter_context(SimBridge(sitl_bridge_config(
                mission, args.speed, local, remote)))
            connect = [f"udpin:127.0.0.1:{remote + i}" for i in range(len(ids))]
            print(f"sim_bridge: {len(ids)} vehicles, speed {args.speed:g}x, offboard ports "
                  f"{remote}..{remote + len(ids) - 1}", file=sys.stderr)
        endpoints = endpoints_from_mission(mission, connect, tlog_dir=out)
        config = runner_config_from_mission(mission, setpoint_rate_hz=args.setpoint_rate_hz)
        estimators = estimators_from_mission(mission)
        clock = VehicleClock() if args.sitl else WallClock()
        # The formation flies the descent itself (as in `companion sim`); NAV_LAND takes over
        # for the last half second, so PX4 detects the touchdown and disarms.
        handover_at = plan.end_s - 0.5
        progress = None if args.quiet else stack.enter_context(
            SimProgress(plan.end_s, label=f"{mission.name} fly"))

        def on_tick(info) -> None:
            controller.after_controller(info)
            if progress is not None and info.mission_t_s is not None:
                progress.update(info.mission_t_s)

        wall0 = time.perf_counter()
        result = fly(endpoints, controller, estimators, config, clock,
                     is_complete=lambda t, states: t >= handover_at, on_tick=on_tick)
        wall = time.perf_counter() - wall0
    print(f"flight: {result.status.name}: {result.message}")
    for vid, o in result.vehicles.items():
        extra = f" ({o.failure})" if o.failure else ""
        print(f"  {vid}: {o.phase.value}, {o.setpoints_sent} setpoints{extra}")
    status = result.exit_code
    if len(recorder.log) == 0:
        print("no control tick was flown: no log, metrics or plots written")
        return status
    extra = {"command": "fly", "sitl": bool(args.sitl), "flight_status": result.status.name,
             "flight_message": result.message, "mission_time_s": result.mission_time_s,
             "wall_time_s": wall}
    metrics, checks, plots = write_outputs(out, recorder.log, mission, plan, extra,
                                           plots=not args.no_plots)
    ok = print_metrics_table(metrics, checks)
    print(f"wrote {out}/log.csv, summary.json, mavlink-*.tlog"
          + (f" and {len(plots)} plots" if plots else ""))
    if status == 0 and not ok:
        return 1
    return status
