"""`companion fly`: the mission through MAVLink, against PX4 (SITL or hardware) or `--sitl`.

The FormationPilot of `companion sim` is the controller of the offboard fleet runner.  With
``--sitl`` the built-in `sim_bridge` plant serves the mission's vehicles (same airframe, wind and
inner loop as `companion sim`) on free UDP ports: by default as a separate process
(``python -m sim_bridge --config ...``, so plant and companion do not share one GIL), or in a
thread of this process (``--sitl-thread``); see :mod:`companion.sitl`.  ``--lockstep`` makes
the plant advance one control period only when every vehicle's setpoint for it arrived, and the
companion's clock advance only with the plant's telemetry: deterministic for a seed, as fast as
the machine allows.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from companion.exit_codes import EXIT_REQUIREMENTS_FAILED
from companion.formation.agent import AgentState
from companion.mission.schema import Mission
from companion.offboard.runner import FlightResult, TickInfo
from companion.options import FlyOptions
from companion.pilot import (
    ROW_EULER_D,
    ROW_REF_ACC,
    ROW_REF_POS,
    ROW_REF_VEL,
    ROW_THRUST,
    FormationPilot,
)
from companion.plan import FlightPlan, build_flight_plan
from companion.recording import TickRecorder
from companion.sitl import (  # noqa: F401 - re-exported
    LOCKSTEP_PLANT_TIMEOUT_S,
    BridgeProcess,
    FaultProxyProcess,
    SitlBridgeError,
    free_port_blocks,
    lockstep_bridge_fields,
    sitl_bridge_config,
)
from companion.spray import SprayGate
from companion.transport.mavlink_codec import PositionTarget
from flightcore.signing import SigningKey

if TYPE_CHECKING:                       # the plant side is imported only when --sitl flies
    from sim_bridge.faultproxy import FaultSpec

@dataclass(frozen=True, slots=True)
class FlyRun:
    """What :func:`fly_run` flew.

    The runner's result, the recorded ticks, the plan and the ``summary.json`` extras, and the
    plant's counters (``--sitl``).
    """

    result: FlightResult
    recorder: TickRecorder
    plan: FlightPlan
    summary: dict[str, Any]
    bridge_stats: dict[str, Any] | None   # --sitl: the plant's counters (None without)
    bridge_line: str | None               # --sitl: one console line about the plant
    vehicle_time_s: float
    wall_time_s: float
    signing_line: str | None              # one console line about signing (None without a key)


#: The lockstep companion waits this long [wall s] for a period's telemetry before it runs on
#: at wall rate (the plant's wait: companion.sitl.LOCKSTEP_PLANT_TIMEOUT_S).
LOCKSTEP_STALL_S = 10.0


class _FlyController:
    """Adapts the FormationPilot to the runner's controller_step and records every tick.

    Uses the pilot's compiled path (``step_rows`` + ``TickRecorder.record_rows``: one numba
    call each per tick, the same floats as ``step`` / ``record``, see
    tests/companion/test_pilot_fast_path.py); the object path cost ~0.3 ms per vehicle and
    tick, a third of the tick budget at --speed 10.
    """

    def __init__(self, mission: Mission, plan, recorder: TickRecorder) -> None:
        self.pilot = FormationPilot(mission, plan)
        self.plan = plan
        self.recorder = recorder
        self.gate = SprayGate(mission, plan)
        self.spray_on = np.zeros(len(mission.vehicles), dtype=bool)
        self.ids = self.pilot.vehicle_ids
        self._index = {vid: i for i, vid in enumerate(self.ids)}
        self._rows = np.full((len(self.ids), 9), np.nan)    # last state per vehicle (pos, vel,
        self._seen = [False] * len(self.ids)                 # euler; ENU/FLU)
        self._stamp = np.zeros(len(self.ids))                # its t_s [companion clock s]
        self._lag = np.zeros(len(self.ids))
        self._started = False
        self._done = False
        self.last_t_s = 0.0
        # control.law px4_position: each vehicle's formation reference goes to PX4 as
        # SET_POSITION_TARGET_LOCAL_NED; the log's command columns get the companion's replica
        # of PX4's position controller on its own estimate (PX4 flies its own copy on its own
        # estimate), as companion sim logs what its in-process PX4 controller flew
        self._px4_position = None
        self._started_px4 = False
        self._period_s = 1.0 / mission.control.rate_hz
        if mission.control.law == "px4_position":
            from companion.sim.setpoint_paths import Px4PositionSetpoints

            self._px4_position = Px4PositionSetpoints(mission, len(self.ids))

    def _tick(self, t_s: float, states, phase: str | None):
        rows = self._rows
        for vid, s in states.items():
            i = self._index[vid]
            r = rows[i]
            r[0:3] = s.pos_enu_m
            r[3:6] = s.vel_enu_m_s
            r[6:9] = s.euler_rad
            self._stamp[i] = s.t_s
            self._seen[i] = True
        if not all(self._seen):
            return None
        np.subtract(self._stamp.max(), self._stamp, out=self._lag)
        if not self._started:
            self.pilot.reset(t_s, {vid: AgentState(t_s, rows[i, 0:3].tolist(),
                                                   rows[i, 3:6].tolist(), rows[i, 6:9].tolist())
                                   for vid, i in self._index.items()})
            self._started = True
        out = self.pilot.step_rows(t_s, rows)
        if self._px4_position is not None:
            dt = t_s - self.last_t_s if self._started_px4 else self._period_s
            self._started_px4 = True
            self._px4_position.apply(dt, rows, out)
        self.last_t_s = t_s
        if phase is None:
            ref = out[:, ROW_REF_POS.start:ROW_REF_POS.start + 2]
            self.spray_on = self.gate.decide(t_s, rows[:, 0:2], rows[:, 3:5], ref)
        else:
            self.spray_on = np.zeros(len(self.ids), dtype=bool)
        self.recorder.record_rows(t_s, phase or self.plan.phase(t_s), self.spray_on, rows, out,
                                  state_lag_s=self._lag)
        return out

    def __call__(self, t_s: float, states):
        out = self._tick(t_s, states, None)
        if out is None:
            return {}
        if self._px4_position is not None:
            targets = {vid: PositionTarget(
                tuple(float(x) for x in out[i, ROW_REF_POS]),       # type: ignore[arg-type]
                tuple(float(x) for x in out[i, ROW_REF_VEL]),       # type: ignore[arg-type]
                tuple(float(x) for x in out[i, ROW_REF_ACC]),       # type: ignore[arg-type]
                float(out[i, ROW_EULER_D][2])) for vid, i in self._index.items()}
            if self.gate.gated:
                return {vid: (targets[vid], bool(self.spray_on[i]))
                        for vid, i in self._index.items()}
            return {vid: (targets[vid],) for vid in self.ids}
        if self.gate.gated:      # the lifecycle sends the spray command on each change
            return {vid: (float(out[i, ROW_THRUST]), out[i, ROW_EULER_D].copy(),
                          bool(self.spray_on[i])) for vid, i in self._index.items()}
        return {vid: (float(out[i, ROW_THRUST]), out[i, ROW_EULER_D].copy())
                for vid, i in self._index.items()}

    def after_controller(self, info) -> None:
        """Keep the log going after the controller handed over to PX4 (Land or Hold).

        The ticks are logged as phase ``px4_land`` / ``px4_hold`` (no setpoints are sent, the
        metrics leave these rows out), with the plan's reference, until every vehicle is landed.
        """
        from companion.offboard.lifecycle import Phase

        t = info.mission_t_s
        if t is None or not self._started or t <= self.last_t_s or self._done:
            return
        phases = set(info.phases.values())
        if phases <= {Phase.LANDED, Phase.ABORTED}:
            self._tick(t, info.states, "landed")
            self._done = True
        elif phases & {Phase.LANDING, Phase.LANDED}:
            self._tick(t, info.states, "px4_land")
        elif Phase.HOLDING in phases:
            # the fleet waits in PX4's Hold before it lands: keep the log going (a gap of
            # hold_before_land_s would hide where the held vehicles went)
            self._tick(t, info.states, "px4_hold")


def holds_summary(holds) -> dict:
    """summary.json's ``mission_holds``: how often and how long mission time was held."""
    total = sum(h.held_s for h in holds)
    big = max(holds, key=lambda h: h.held_s, default=None)
    return {"count": len(holds), "total_s": total,
            "largest_s": big.held_s if big else 0.0,
            "largest_at_mission_s": big.mission_t_s if big else None,
            "largest_reason": big.reason if big else None,
            "events": [{"mission_t_s": h.mission_t_s, "held_s": h.held_s, "ticks": h.ticks,
                        "reason": h.reason} for h in holds[:50]]}


def hold_lines(holds, at_least_s: float = 0.1) -> list[str]:
    """Console lines: the notable mission-time holds, then a total."""
    if not holds:
        return []
    lines = [f"  mission held {h.held_s:.2f} s at t = {h.mission_t_s:.1f} s: {h.reason}"
             for h in holds if h.held_s >= at_least_s][:10]
    total = sum(h.held_s for h in holds)
    return [f"mission time held {len(holds)} time(s), {total:.2f} s in all "
            "(never flown through)"] + lines


def fly_mission(mission: Mission, opts: FlyOptions, out: Path) -> int:
    """Run `companion fly`; returns the process exit status."""
    from companion.report.console import print_metrics_table
    from companion.report.outputs import write_outputs

    if opts.lockstep and not opts.sitl:
        raise SitlBridgeError("--lockstep needs --sitl (a lockstep plant)")
    run = fly_run(mission, opts, out)
    result, recorder = run.result, run.recorder
    print(f"flight: {result.status.name}: {result.message}")
    for vid, o in result.vehicles.items():
        extra = f" ({o.failure})" if o.failure else ""
        print(f"  {vid}: {o.phase.value}, {o.setpoints_sent} setpoints{extra}")
        for w in o.warnings:
            print(f"  {vid}: warning: {w}")
    for line in hold_lines(result.holds):
        print(line)
    if run.bridge_line:
        print(run.bridge_line)
    if run.signing_line:
        print(run.signing_line)
    lf = run.summary.get("link_faults")
    if lf:
        print(link_faults_line(lf))
    status = result.exit_code
    if len(recorder.log) == 0:
        print("no control tick was flown: no log, metrics or plots written")
        return status
    from companion.offboard.runner import ExitStatus

    metrics, checks, plots = write_outputs(out, recorder.log, mission, run.plan,
                                           run.summary, plots=not opts.no_plots,
                                           completed=result.status is ExitStatus.COMPLETED)
    ok = print_metrics_table(metrics, checks)
    print(f"wrote {out}/log.csv, summary.json, mavlink-*.tlog"
          + (f" and {len(plots)} plots" if plots else ""))
    if status == ExitStatus.COMPLETED.exit_code and not ok:
        return EXIT_REQUIREMENTS_FAILED
    return status


def fly_run(mission: Mission, opts: FlyOptions, out: Path, *,
            record_setpoint_arrivals: bool = False, mission_duration_s: float | None = None,
            tick_hook: Callable[[TickInfo], None] | None = None,
            plant_fields: dict[str, Any] | None = None) -> FlyRun:
    """Fly the mission through MAVLink and return what was flown (no output files).

    Used by :func:`fly_mission` and the benchmark (``record_setpoint_arrivals``: the plant keeps
    each setpoint's arrival time; ``mission_duration_s``: land after that much mission time;
    ``tick_hook(info)``: called with the runner's TickInfo every tick, for tests that disturb a
    flight; ``plant_fields``: more BridgeConfig fields of the ``--sitl`` plant, e.g. the drawn
    conditions of a campaign flight).
    """
    from companion.offboard.lifecycle import lockstep_stream_rates
    from companion.offboard.runner import fly
    from companion.offboard.wiring import (
        endpoints_from_mission,
        estimators_from_mission,
        runner_config_from_mission,
    )
    from companion.report.console import SimProgress
    from companion.transport.clock import LockstepClock, VehicleClock, WallClock

    sitl = opts.sitl
    in_thread = opts.sitl_thread
    lockstep = opts.lockstep
    boot_heading = opts.boot_heading or "north"
    key_path, signing_key, provision = signing_from_options(mission, opts)
    faults = link_faults_from_options(opts, len(mission.vehicles))
    gcs_port = opts.gcs_port
    if plant_fields and not sitl:
        raise SitlBridgeError("plant fields need --sitl (they configure its plant)")
    if gcs_port is not None and not sitl:
        raise SitlBridgeError("--gcs-port needs --sitl (it is the plant's GCS link)")
    speed = opts.speed
    if speed is None or speed <= 0:
        speed = math.inf if (lockstep or (speed is not None and speed <= 0)) else 1.0
    plan = build_flight_plan(mission)
    ids = [v.id for v in mission.vehicles]
    leader = next(v.id for v in mission.vehicles if v.role == "leader")
    recorder = TickRecorder(ids, leader, [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m,
                                           o.height_m) for o in mission.obstacles],
                            4.0 * mission.vehicle_model.max_thrust_per_motor_n)
    controller = _FlyController(mission, plan, recorder)
    from companion.kernels import warm_up_flight_kernels

    warm_up_flight_kernels(mission, plan)   # before any plant runs or vehicle is armed
    config = runner_config_from_mission(mission, setpoint_rate_hz=opts.setpoint_rate_hz,
                                        mission_duration_s=mission_duration_s)
    period_s = 1.0 / config.setpoint_rate_hz
    lock_fields = lockstep_bridge_fields(period_s) if lockstep else None
    if lockstep:
        config = dataclasses.replace(
            config, lifecycle=dataclasses.replace(
                config.lifecycle, stream_always=True,
                stream_rates_hz=lockstep_stream_rates(config.lifecycle.stream_rates_hz)))
    if signing_key is not None:
        config = dataclasses.replace(config, lifecycle=dataclasses.replace(
            config.lifecycle, signing_key=signing_key, provision_signing=provision))
    connect = list(opts.connect) if opts.connect is not None else None
    bridge_proc: BridgeProcess | None = None
    bridge_thread = None
    proxy = None
    with ExitStack() as stack:
        if sitl:
            local, remote = free_port_blocks(len(ids))
            connect = [f"udpin:127.0.0.1:{remote + i}" for i in range(len(ids))]
            plant_remote = remote
            if faults is not None:
                # the plant sends to the proxy, the proxy to our ports (sim_bridge.faultproxy)
                from sim_bridge.config import free_udp_port_block

                plant_remote = free_udp_port_block(len(ids), start=remote + len(ids) + 10)
        endpoints = endpoints_from_mission(mission, connect, tlog_dir=out,
                                           signing_key=signing_key)
        if sitl:
            # Bind our ports before the plant starts: none of its telemetry is lost, and a
            # lockstep plant's first period (sent once) reaches us.
            for lk in {id(e.link): e.link for e in endpoints}.values():
                lk.connect()
                stack.callback(lk.close)
            mode = "thread" if in_thread else "process"
            # the plant sends to plant_remote (the fault proxy's ports with --link-faults)
            bcfg = sitl_bridge_config(
                mission, speed, local, plant_remote, boot_heading=boot_heading,
                gcs_port=gcs_port, record_setpoint_arrivals=record_setpoint_arrivals,
                signing_accept_setup=provision, control_port=0 if faults else None,
                **(lock_fields or {}), **(plant_fields or {}))
            if in_thread:
                from sim_bridge.bridge import SimBridge

                # the key itself only in this process's plant; the child reads its file
                bridge_thread = stack.enter_context(SimBridge(dataclasses.replace(
                    bcfg, signing_key=None if provision else signing_key)))
                control_port = bridge_thread.control_port()
            else:
                from sim_bridge import kernels as plant_kernels

                if not plant_kernels.cache_is_warm():
                    print(f"sim_bridge: compiling plant kernels, first run only, "
                          f"~{plant_kernels.FIRST_COMPILE_ESTIMATE_S} s or more (the plant starts "
                          f"after)", file=sys.stderr, flush=True)
                bridge_proc = BridgeProcess(bcfg, Path(out) / "sim_bridge.log",
                                            signing_key_file=None if provision else key_path)
                stack.callback(bridge_proc.stop)
                bridge_proc.start()
                ready = bridge_proc.ready      # set by start(): the plant reported its ports
                control_port = ready.get("control_port") if ready is not None else None
            if faults is not None:
                # fault times count from here: the plant is up, the pre-flight about to start
                proxy = FaultProxyProcess(len(ids), plant_remote, remote, faults.text,
                                          Path(out) / "faultproxy.log", control_port, speed)
                stack.callback(proxy.stop)
                proxy.start()
                print(f"link faults: {faults.text}", file=sys.stderr)
            print(f"sim_bridge ({mode}): {len(ids)} vehicles, speed "
                  f"{'unpaced' if not math.isfinite(speed) else f'{speed:g}x'}"
                  f"{', lockstep' if lockstep else ''}, offboard ports "
                  f"{remote}..{remote + len(ids) - 1}", file=sys.stderr)
        estimators = estimators_from_mission(mission)
        clock: LockstepClock | VehicleClock | WallClock
        if lockstep:
            clock = LockstepClock([v.mavlink.system_id for v in mission.vehicles], period_s,
                                  stall_timeout_s=LOCKSTEP_STALL_S)
        else:
            # The plant declared its speed: the fitted rate may be lower (an overloaded plant),
            # never higher.
            clock = VehicleClock(max_rate=speed) if sitl else WallClock()
        # The formation flies the descent itself (as in `companion sim`); NAV_LAND takes over
        # for the last half second, so PX4 detects the touchdown and disarms.
        handover_at = plan.end_s - 0.5
        progress = None if opts.quiet else stack.enter_context(
            SimProgress(plan.end_s, label=f"{mission.name} fly"))

        def on_tick(info) -> None:
            controller.after_controller(info)
            if tick_hook is not None:
                tick_hook(info)
            if progress is not None and info.mission_t_s is not None:
                progress.update(info.mission_t_s)

        wall0 = time.perf_counter()
        t0 = clock.now_s()
        result = fly(endpoints, controller, estimators, config, clock,
                     is_complete=lambda t, states: t >= handover_at, on_tick=on_tick)
        wall = time.perf_counter() - wall0
        vehicle_time = clock.now_s() - t0
    bridge_stats = None
    if bridge_proc is not None:
        bridge_stats = bridge_proc.stats()
    elif bridge_thread is not None:
        bridge_stats = {"sim_time_s": bridge_thread.t_s,
                        "lockstep_timeouts": bridge_thread.lockstep_timeouts,
                        "ticks_behind": bridge_thread.ticks_behind,
                        "stats": bridge_thread.stats(),
                        "payload_records": bridge_thread.payload_records(),
                        "plant": bridge_thread.plant_report()}
        if bridge_thread.setpoint_arrivals is not None:
            bridge_stats["setpoint_arrivals_s"] = bridge_thread.setpoint_arrivals
    signing = signing_summary(signing_key, provision, endpoints, bridge_stats)
    summary_faults = None
    if proxy is not None and faults is not None:    # the proxy runs only with faults
        stats = proxy.stats()
        summary_faults = {"spec": faults.text, "proxy": stats or {},
                          "proxy_error": None if stats is not None else
                          f"the fault proxy wrote no counters (log {proxy.log_path})"}
    summary = {"command": "fly", "sitl": sitl, "inner_loop": mission.autopilot.inner_loop,
               "flight_status": result.status.name,
               "flight_message": result.message, "mission_time_s": result.mission_time_s,
               "wall_time_s": wall, "vehicle_time_s": vehicle_time,
               "speed_factor": vehicle_time / wall if wall > 0 else None,
               "mission_holds": holds_summary(result.holds), "signing": signing,
               "link_faults": summary_faults}
    sprays = {vid: o.spray for vid, o in result.vehicles.items() if o.spray is not None}
    if sprays:
        summary["spray_commands"] = sprays
    if isinstance(clock, VehicleClock):
        summary["vehicle_clock"] = {"rate": clock.rate, "max_rate": clock.max_rate,
                                    "bursts": clock.bursts, "stalls": clock.stalls,
                                    "resyncs": clock.resyncs}
    line = None
    if sitl:
        summary["sitl_mode"] = "thread" if in_thread else "process"
        summary["boot_heading"] = boot_heading
        summary["plant_estimator"] = mission.autopilot.estimator_kind()
        summary["lockstep"] = lockstep
        line = (f"sim_bridge: {vehicle_time:.1f} s of vehicle time in {wall:.1f} s wall "
                f"({vehicle_time / max(wall, 1e-9):.2f}x)")
        if bridge_stats is not None:
            summary["bridge_lockstep_timeouts"] = bridge_stats.get("lockstep_timeouts")
            # times the paced plant fell > 50 ms behind and let simulated time stand still
            summary["plant_lag_drops"] = bridge_stats.get("ticks_behind")
            if bridge_stats.get("payload_records") and sprays:
                summary["plant_payload_records"] = bridge_stats["payload_records"]
            if lockstep:
                line += f", plant lockstep timeouts {bridge_stats.get('lockstep_timeouts')}"
        if isinstance(clock, LockstepClock):           # i.e. with --lockstep
            summary["lockstep_stalls"] = clock.stalls
            line += f", companion stalls {clock.stalls}"
    return FlyRun(result=result, recorder=recorder, plan=plan, summary=summary,
                  bridge_stats=bridge_stats, bridge_line=line, vehicle_time_s=vehicle_time,
                  wall_time_s=wall, signing_line=signing_line(signing))


def link_faults_line(lf: dict) -> str:
    """One console line: what the fault proxy did, per direction, summed over vehicles."""
    tot: dict[str, dict[str, int]] = {"up": {}, "down": {}}
    for key, st in lf["proxy"].items():
        if "." not in key:
            continue
        d = tot[key.rsplit(".", 1)[1]]
        for k, n in st.items():
            d[k] = d.get(k, 0) + n
    parts = []
    for direction, st in tot.items():
        lost = sum(n for k, n in st.items() if k.startswith("lost_"))
        parts.append(f"{direction} {st.get('received', 0)} in, {lost} lost, "
                     f"{st.get('duplicated', 0)} duplicated, {st.get('reordered', 0)} reordered")
    reboots = lf["proxy"].get("reboots") or []
    return (f"link faults ({lf['spec']}): " + "; ".join(parts)
            + (f"; {len(reboots)} reboot(s)" if reboots else ""))


def link_faults_from_options(opts: FlyOptions, n_vehicles: int) -> FaultSpec | None:
    """``--link-faults SPEC`` as a :class:`sim_bridge.faultproxy.FaultSpec` (None without)."""
    text = opts.link_faults
    if not text:
        return None
    speed = opts.speed
    if not opts.sitl or opts.lockstep or (speed is not None and speed <= 0):
        raise SitlBridgeError("--link-faults needs --sitl with a paced plant (--speed K > 0, not "
                              "--lockstep: a lockstep plant would wait out every lost setpoint)")
    from sim_bridge.faultproxy import parse_fault_spec

    try:
        spec = parse_fault_spec(text)
    except ValueError as exc:
        raise SitlBridgeError(f"--link-faults: {exc}") from None
    bad = [r.vehicle for r in spec.reboots if r.vehicle >= n_vehicles]
    if bad:
        raise SitlBridgeError(f"--link-faults: reboot of vehicle index {bad[0]}, the mission has "
                              f"{n_vehicles} (0..{n_vehicles - 1})")
    return spec


def signing_from_options(mission: Mission,
                         opts: FlyOptions) -> tuple[Path | None, SigningKey | None, bool]:
    """Return (key file, SigningKey or None, provision?) of the run.

    From ``--signing-key-file`` (else the mission's ``transport.signing_key_file``) and
    ``--provision-signing``.
    """
    from companion.errors import MissionError
    from companion.transport.signing import load_signing_key

    path = opts.signing_key_file or mission.transport.signing_key_file
    provision = opts.provision_signing
    if path is None:
        if provision:
            raise MissionError("--provision-signing", "needs a key: give --signing-key-file or "
                                                      "transport.signing_key_file")
        return None, None, False
    return Path(path), load_signing_key(path), provision


def signing_summary(key, provision: bool, endpoints, bridge_stats: dict | None) -> dict | None:
    """summary.json's ``signing``: what was signed, what came back signed, what was refused."""
    if key is None:
        return None
    links = {id(e.link): e.link for e in endpoints}.values()
    received: dict[str, int] = {}
    dropped: dict[str, int] = {}
    for lk in links:
        for k, n in lk.signature_counts.items():
            received[k] = received.get(k, 0) + n
        for k, n in lk.signature_drops.items():
            dropped[k] = dropped.get(k, 0) + n
    out = {"key_fingerprint": key.fingerprint, "provisioned": provision,
           "sent_signed": sum(sum(lk.sent_count.values()) for lk in links),
           "received": received, "dropped": dropped}
    if bridge_stats is not None:
        rej: dict[str, int] = {}
        for counters in bridge_stats.get("stats", {}).values():
            for k, n in counters.items():
                if k.startswith("signing_"):
                    rej[k] = rej.get(k, 0) + n
        out["plant"] = rej
    return out


def signing_line(signing: dict | None) -> str | None:
    """One console line about signing (None without a key)."""
    if signing is None:
        return None
    rec = signing["received"]
    line = (f"signing: key {signing['key_fingerprint']}, {signing['sent_signed']} messages sent "
            f"signed; received {rec.get('ok', 0)} correctly signed, {rec.get('unsigned', 0)} "
            f"unsigned, {sum(signing['dropped'].values())} dropped")
    plant = signing.get("plant")
    if plant is not None:
        rejected = sum(n for k, n in plant.items() if k.startswith("signing_rejected"))
        line += f"; plant accepted {plant.get('signing_accepted', 0)}, rejected {rejected}"
    return line
