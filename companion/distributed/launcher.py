"""`companion fly MISSION --sitl --distributed`: plant, relay, a companion process each.

The plant, a relay and one companion process per vehicle on this machine, their logs merged
into the usual outputs.

* the plant: `sim_bridge` as its own process, as ``--sitl`` starts it, with the offboard-loss
  action PX4 needs under one companion per drone (``COM_OBL_RC_ACT = 4``, Land;
  docs/deployment.md section 2): a vehicle whose companion dies lands by itself;
* the peer network: :mod:`companion.distributed.relay` (one UDP fan-out port, as a
  mavlink-router would be on the drones' network);
* per vehicle ``companion fly MISSION --vehicle V --connect udpin:127.0.0.1:<its port>
  --peers udpout:127.0.0.1:<relay> --fleet-clock vehicle --out OUT/V``, output in
  ``OUT/V/companion.log``.

Stopping: Ctrl-C / SIGTERM goes to every companion as SIGINT (each lands its vehicle; the plant
and the relay run until they are done).  A companion that dies (killed by a signal, or an
exit status that is no flight outcome) leaves its vehicle to PX4's offboard-loss Land; the
others react to its silence as section 8 says (hold, then land after ``land_after_s``), and
after that grace they are stopped (SIGINT: land) so no vehicle flies on unattended.

The plant's GCS stream (unless ``--gcs-port`` takes it for QGroundControl) is recorded as
``OUT/mavlink-gcs.tlog``: the vehicles' own account of the flight, which
companion.report.vehicle_end_states reads (a killed companion's own tlog ends when it dies).

Outputs: ``log.csv`` / ``summary.json`` / plots of the merged rows (companion.report, the same
checks as the single process), ``summary.json["companions"]`` with each process's end, and the
exit status of the single process (the first companion's flight outcome that is not COMPLETED,
or the checks').
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from companion.errors import MissionError
from companion.exit_codes import EXIT_REQUIREMENTS_FAILED
from companion.mission.schema import Mission
from companion.offboard.runner import ExitStatus
from companion.options import FlyOptions
from companion.report.log import COL, GROUPS, PHASE_CODE, TickLog
from companion.sitl import BridgeProcess

#: How long [wall s] a companion gets to land its vehicle after SIGINT before it is killed.
STOP_TIMEOUT_S = 120.0
# a companion's exit status that is a flight outcome (anything else: it died)
_FLIGHT_CODES = {s.exit_code for s in ExitStatus if s is not ExitStatus.INTERNAL_ERROR}
_DIED = ExitStatus.INTERNAL_ERROR.exit_code


def check_distributed_options(mission: Mission, opts: FlyOptions) -> None:
    """Clear errors for options ``--distributed`` cannot take."""
    if not opts.sitl:
        raise MissionError("--distributed", "needs --sitl (it starts the plant and one "
                                            "companion per vehicle on this machine)")
    for flag, bad in (("--lockstep", opts.lockstep), ("--sitl-thread", opts.sitl_thread),
                      ("--connect", opts.connect is not None),
                      ("--link-faults", opts.link_faults is not None),
                      ("--signing-key-file", opts.signing_key_file is not None)):
        if bad:
            raise MissionError(flag, "not with --distributed (not built for one companion "
                                     "per vehicle)")
    ids = [v.id for v in mission.vehicles]
    for flag, text in (("--kill-companion", opts.kill_companion),
                       ("--peer-drop", opts.peer_drop)):
        if text is None:
            continue
        vid = text.split("@", 1)[0]
        if "@" not in text or vid not in ids:
            raise MissionError(flag, f"{text!r}: expected VEHICLE@... with VEHICLE one of {ids}")


def _relay_process(port: int, drop: str | None, leader_sysid: int,
                   log_path: Path) -> BridgeProcess:
    # BridgeProcess's start/stop/ready-file handling with the relay's command line
    rp = BridgeProcess.__new__(BridgeProcess)
    import tempfile

    rp.name = "relay"
    rp.log_path = log_path
    tmp = Path(tempfile.mkdtemp(prefix="relay-"))
    rp._tmp = str(tmp)
    rp.ready_path = tmp / "ready.json"
    rp.stats_path = tmp / "stats.json"
    rp.start_timeout_s = 60.0
    rp.proc = None
    rp.ready = None
    rp.command = [sys.executable, "-m", "companion.distributed.relay", "--port", str(port),
                  "--leader-sysid", str(leader_sysid), "--ready-file", str(rp.ready_path),
                  "--stats-file", str(rp.stats_path), "--parent-pid", str(os.getpid())]
    if drop:
        rp.command += ["--drop", drop]
    return rp


def companion_command(mission_path: Path, vid: str, port: int, relay_port: int,
                      out: Path, opts: FlyOptions, overrides) -> list[str]:
    """Return the command line of one vehicle's companion process."""
    speed = opts.speed if opts.speed is not None and opts.speed > 0 else 1.0
    cmd = [sys.executable, "-m", "companion.cli", "fly", str(mission_path), "--vehicle", vid,
           "--connect", f"udpin:127.0.0.1:{port}", "--peers",
           f"udpout:127.0.0.1:{relay_port}", "--fleet-clock", "vehicle", "--speed", f"{speed:g}",
           "--out", str(out), "--quiet"]
    if overrides.inner_loop is not None:
        cmd += ["--inner-loop", overrides.inner_loop]
    if overrides.estimator is not None:
        cmd += ["--estimator", overrides.estimator]
    if opts.setpoint_rate_hz is not None:
        cmd += ["--setpoint-rate-hz", f"{opts.setpoint_rate_hz:g}"]
    if opts.mission_duration_s is not None:
        cmd += ["--mission-duration-s", f"{opts.mission_duration_s:g}"]
    if opts.land_after_s is not None:
        cmd += ["--land-after-s", f"{opts.land_after_s:g}"]
    if opts.kill_companion is not None and opts.kill_companion.split("@")[0] == vid:
        cmd += ["--die-at-mission-s", opts.kill_companion.split("@", 1)[1]]
    return cmd


def merge_logs(ids: list[str], dirs: dict[str, Path]) -> TickLog:
    """Every companion's ``log.csv`` (its own rows) as one fleet log, mission order."""
    parts = []
    for i, vid in enumerate(ids):
        path = dirs[vid] / "log.csv"
        if not path.exists():
            continue
        one = TickLog.from_csv(path)
        if len(one) == 0:
            continue
        rows = one.data.copy()
        rows[:, COL["vehicle"]] = i
        parts.append(rows)
    _nearest_vehicle(parts)
    _landed_to_the_end(parts)
    log = TickLog(ids, capacity_ticks=max(1, sum(p.shape[0] for p in parts)))
    for rows in parts:
        log.append_rows(rows)
    return log


def _landed_to_the_end(parts: list[np.ndarray]) -> None:
    """Keep a landed vehicle landed to the fleet's last row.

    A vehicle whose companion logged it landed stays landed until the last companion's
    last row (in one process the fleet's last tick has every vehicle landed): its last row
    repeated at that time, so the metrics see the fleet landed together.
    """
    t_col, p_col = COL["t_s"], COL["phase"]
    landed = float(PHASE_CODE["landed"])
    t_end = max((float(np.max(p[:, t_col])) for p in parts), default=0.0)
    for k, rows in enumerate(parts):
        last = rows[int(np.argmax(rows[:, t_col]))]
        if last[p_col] == landed and last[t_col] < t_end:
            tail = last.copy()
            tail[t_col] = t_end
            parts[k] = np.vstack([rows, tail])


def _nearest_vehicle(parts: list[np.ndarray]) -> None:
    """Recompute ``nearest_vehicle_m`` of every row from the merged positions.

    A companion logs only its own position: the others' positions interpolated to each row's time.
    """
    pos = GROUPS["pos_enu_m"]
    t_col, n_col = COL["t_s"], COL["nearest_vehicle_m"]
    for k, rows in enumerate(parts):
        best = np.full(rows.shape[0], np.inf)
        for j, other in enumerate(parts):
            if j == k:
                continue
            o = other[np.argsort(other[:, t_col], kind="stable")]
            d2 = np.zeros(rows.shape[0])
            for a in range(3):
                c = pos.start + a
                d2 += (rows[:, c] - np.interp(rows[:, t_col], o[:, t_col], o[:, c])) ** 2
            best = np.minimum(best, np.sqrt(d2))
        rows[:, n_col] = best


def fly_distributed(mission: Mission, mission_path: Path, overrides, opts: FlyOptions,
                    out: Path) -> int:
    """Run `companion fly --sitl --distributed`; returns the process exit status."""
    from companion.kernels import warm_up_flight_kernels
    from companion.plan import build_flight_plan
    from companion.sitl import free_port_blocks, sitl_bridge_config
    from companion.transport.link import MavLink
    from sim_bridge.config import free_udp_port_block

    out.mkdir(parents=True, exist_ok=True)
    ids = [v.id for v in mission.vehicles]
    leader = next(v for v in mission.vehicles if v.role == "leader")
    sysid = {v.id: v.mavlink.system_id for v in mission.vehicles}
    speed = opts.speed if opts.speed is not None and opts.speed > 0 else 1.0
    plan = build_flight_plan(mission)
    warm_up_flight_kernels(mission, plan)       # compiled once here; the children load them
    local, remote = free_port_blocks(len(ids))
    relay_port = free_udp_port_block(1, start=remote + len(ids) + 10)
    # the plant's GCS stream, recorded as the vehicles' own account of the flight
    # (companion.report.vehicle_end_states reads it: a killed companion's tlog ends early)
    watch = None
    gcs_port = opts.gcs_port
    if gcs_port is None:
        gcs_port = free_udp_port_block(1, start=relay_port + 10)
        watch = MavLink(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190,
                        tlog_path=out / "mavlink-gcs.tlog")
    bcfg = sitl_bridge_config(mission, speed, local, remote,
                              boot_heading=opts.boot_heading or "north",
                              gcs_port=gcs_port, params={"COM_OBL_RC_ACT": 4})
    drop = None
    if opts.peer_drop is not None:
        vid, span = opts.peer_drop.split("@", 1)
        drop = f"{sysid[vid]}@{span}"
    bridge = BridgeProcess(bcfg, out / "sim_bridge.log")
    relay = _relay_process(relay_port, drop, leader.mavlink.system_id, out / "relay.log")
    sup = _Supervisor(opts.land_after_s, speed, watch)
    old = {s: signal.signal(s, sup.on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    wall0 = time.perf_counter()
    try:
        if watch is not None:
            watch.connect()
        bridge.start()
        relay.start()
        for i, vid in enumerate(ids):
            sup.start(vid, companion_command(mission_path, vid, remote + i, relay_port,
                                             out / vid, opts, overrides), out / vid)
        print(f"sim_bridge (process): {len(ids)} vehicles, speed {speed:g}x; relay on "
              f"127.0.0.1:{relay_port}; companions "
              + ", ".join(f"{v} (pid {p.pid})" for v, p in sup.children.items()),
              file=sys.stderr, flush=True)
        sup.run()
    finally:
        sup.land_and_wait()         # also after an exception here: nobody left in Offboard
        relay.stop()
        bridge.stop()
        if watch is not None:
            watch.close()
        for s, h in old.items():
            signal.signal(s, h)
    return _report(mission, plan, ids, out, opts, sup, speed,
                   time.perf_counter() - wall0, relay.stats())


class _Supervisor:
    """The companion processes: started, watched, stopped (module docstring)."""

    def __init__(self, land_after_s: float | None, speed: float, watch) -> None:
        from companion.distributed.vehicle_pilot import DEFAULT_LAND_AFTER_S

        self.children: dict[str, subprocess.Popen] = {}
        self.died: dict[str, str] = {}
        self.signal: str | None = None
        self.stopped_at: float | None = None
        self.grace_until: float | None = None
        self.land_after_s = DEFAULT_LAND_AFTER_S if land_after_s is None else land_after_s
        self.speed = speed
        self.watch = watch

    def on_signal(self, signum, frame) -> None:
        self.signal = signal.Signals(signum).name

    def start(self, vid: str, cmd: list[str], out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "companion.log", "wb") as child_log:
            # own session: a terminal Ctrl-C reaches the launcher only, which forwards it
            self.children[vid] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL,
                                                  stdout=child_log, stderr=subprocess.STDOUT,
                                                  start_new_session=True)

    def _pump(self) -> None:
        if self.watch is not None:
            try:
                self.watch.poll()
            except OSError:
                pass

    def _alive(self) -> list[subprocess.Popen]:
        return [p for p in self.children.values() if p.poll() is None]

    def _stop_all(self) -> None:
        if self.stopped_at is None:
            self.stopped_at = time.monotonic()
        for p in self._alive():
            p.send_signal(signal.SIGINT)            # each lands its vehicle

    def run(self) -> None:
        while self._alive():
            now = time.monotonic()
            for vid, p in self.children.items():
                rc = p.returncode
                if rc is not None and vid not in self.died and rc not in _FLIGHT_CODES:
                    self.died[vid] = (f"killed by {signal.Signals(-rc).name}" if rc < 0
                                      else f"exit status {rc}")
                    print(f"companion of {vid} died ({self.died[vid]}): the others react to "
                          "its silence, then land", file=sys.stderr, flush=True)
                    if self.grace_until is None:
                        self.grace_until = now + (self.land_after_s + 5.0) / self.speed
            if self.stopped_at is None and (
                    self.signal is not None
                    or (self.grace_until is not None and now >= self.grace_until)):
                self._stop_all()
            if self.stopped_at is not None and now - self.stopped_at > STOP_TIMEOUT_S:
                for p in self._alive():
                    p.kill()
            self._pump()
            time.sleep(0.05)

    def land_and_wait(self) -> None:
        if self._alive():
            self._stop_all()
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while self._alive() and time.monotonic() < deadline:
            self._pump()
            time.sleep(0.05)
        for p in self._alive():
            p.kill()
            p.wait(5.0)


def _report(mission: Mission, plan, ids: list[str], out: Path, opts: FlyOptions,
            sup: _Supervisor, speed: float, wall: float, relay_stats) -> int:
    """Per-companion lines, the merged log and the usual outputs; the exit status."""
    from companion.report.console import print_metrics_table
    from companion.report.outputs import write_outputs

    ends: dict[str, dict] = {}
    for vid in ids:
        try:
            ends[vid] = json.loads((out / vid / "vehicle.json").read_text())
        except (OSError, ValueError):
            ends[vid] = {"flight_status": None}
        if vid in sup.died:
            ends[vid]["died"] = sup.died[vid]
        p = sup.children.get(vid)
        ends[vid]["returncode"] = None if p is None else p.returncode
    status = _exit_status(ids, sup.children, sup.died)
    for vid in ids:
        e = ends[vid]
        print(f"  {vid}: {e.get('died') or e.get('flight_status')}: "
              f"{e.get('flight_message', '')}")
    summary = {"command": "fly", "sitl": True, "distributed": True,
               "inner_loop": mission.autopilot.inner_loop, "speed": speed,
               "wall_time_s": wall, "exit_status": status,
               "flight_status": "COMPLETED" if status == 0 else
               ("DIED" if sup.died else next(ends[v]["flight_status"] for v in ids
                                             if ends[v].get("returncode") != 0)),
               "interrupted_by": sup.signal, "companions": ends, "relay": relay_stats}
    log = merge_logs(ids, {vid: out / vid for vid in ids})
    silent = [vid for i, vid in enumerate(ids) if not (log.data[:, COL["vehicle"]] == i).any()]
    if silent:
        print(f"no control tick logged by {silent}: no merged log, metrics or plots")
        summary["metrics"] = None
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
        return status if status != 0 else EXIT_REQUIREMENTS_FAILED
    metrics, checks, plots = write_outputs(out, log, mission, plan, summary,
                                           plots=not opts.no_plots, completed=status == 0)
    ok = print_metrics_table(metrics, checks)
    print(f"wrote {out}/log.csv, summary.json, <vehicle>/mavlink-0.tlog"
          + (f" and {len(plots)} plots" if plots else ""))
    if status == 0 and not ok:
        return EXIT_REQUIREMENTS_FAILED
    return status


def _exit_status(ids, children, died) -> int:
    """Return the launcher's exit status.

    A companion that died: INTERNAL_ERROR (17), as the single process's exit when its
    controller fails; else the first companion (mission order) whose flight did not
    complete; else 0.
    """
    if died:
        return _DIED
    for vid in ids:
        rc = children[vid].returncode if vid in children else None
        if rc is None:
            return _DIED
        if rc != 0:
            return rc if rc in _FLIGHT_CODES else _DIED
    return ExitStatus.COMPLETED.exit_code
