"""`companion fly MISSION --sitl --distributed`: the plant, a relay and one companion process
per vehicle on this machine, their logs merged into the usual outputs.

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

from companion.errors import MissionError
from companion.exit_codes import EXIT_REQUIREMENTS_FAILED
from companion.mission.schema import Mission
from companion.options import FlyOptions
from companion.report.log import COL, TickLog
from companion.sitl import BridgeProcess

#: How long [wall s] a companion gets to land its vehicle after SIGINT before it is killed.
STOP_TIMEOUT_S = 120.0
_FLIGHT_CODES = {0, 10, 11, 12, 13, 14, 15, 16}     # ExitStatus codes other than INTERNAL_ERROR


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
    """The command line of one vehicle's companion process."""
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
    log = TickLog(ids, capacity_ticks=max(1, sum(p.shape[0] for p in parts)))
    for rows in parts:
        log.append_rows(rows)
    return log


def fly_distributed(mission: Mission, mission_path: Path, overrides, opts: FlyOptions,
                    out: Path) -> int:
    """Run `companion fly --sitl --distributed`; returns the process exit status."""
    from companion.distributed.vehicle_pilot import DEFAULT_LAND_AFTER_S
    from companion.kernels import warm_up_flight_kernels
    from companion.plan import build_flight_plan
    from companion.report.console import print_metrics_table
    from companion.report.outputs import write_outputs
    from companion.sitl import free_port_blocks, sitl_bridge_config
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
    bcfg = sitl_bridge_config(mission, speed, local, remote,
                              boot_heading=opts.boot_heading or "north",
                              gcs_port=opts.gcs_port, params={"COM_OBL_RC_ACT": 4})
    drop = None
    if opts.peer_drop is not None:
        vid, span = opts.peer_drop.split("@", 1)
        drop = f"{sysid[vid]}@{span}"
    bridge = BridgeProcess(bcfg, out / "sim_bridge.log")
    relay = _relay_process(relay_port, drop, leader.mavlink.system_id, out / "relay.log")
    children: dict[str, subprocess.Popen] = {}
    dirs = {vid: out / vid for vid in ids}
    stop: dict[str, str | None] = {"signal": None}

    def on_signal(signum, frame) -> None:
        stop["signal"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    died: dict[str, str] = {}
    stopped_at: float | None = None
    grace_until: float | None = None
    land_after = DEFAULT_LAND_AFTER_S if opts.land_after_s is None else opts.land_after_s
    wall0 = time.perf_counter()
    try:
        bridge.start()
        relay.start()
        for i, vid in enumerate(ids):
            dirs[vid].mkdir(parents=True, exist_ok=True)
            with open(dirs[vid] / "companion.log", "wb") as child_log:
                # own session: a terminal Ctrl-C reaches the launcher only, which forwards it
                children[vid] = subprocess.Popen(
                    companion_command(mission_path, vid, remote + i, relay_port, dirs[vid],
                                      opts, overrides),
                    stdin=subprocess.DEVNULL, stdout=child_log, stderr=subprocess.STDOUT,
                    start_new_session=True)
        print(f"sim_bridge (process): {len(ids)} vehicles, speed {speed:g}x; relay on "
              f"127.0.0.1:{relay_port}; companions "
              + ", ".join(f"{v} (pid {p.pid})" for v, p in children.items()), file=sys.stderr)
        while any(p.poll() is None for p in children.values()):
            now = time.monotonic()
            for vid, p in children.items():
                rc = p.returncode
                if rc is not None and vid not in died and rc not in _FLIGHT_CODES:
                    died[vid] = (f"killed by {signal.Signals(-rc).name}" if rc < 0
                                 else f"exit status {rc}")
                    print(f"companion of {vid} died ({died[vid]}): the others react to its "
                          f"silence, then land", file=sys.stderr)
                    if grace_until is None:
                        grace_until = now + (land_after + 5.0) / speed
            why = stop["signal"] or ("grace after a companion died"
                                     if grace_until is not None and now >= grace_until else None)
            if why is not None and stopped_at is None:
                stopped_at = now
                for p in children.values():
                    if p.poll() is None:
                        p.send_signal(signal.SIGINT)        # each lands its vehicle
            if stopped_at is not None and now - stopped_at > STOP_TIMEOUT_S:
                for p in children.values():
                    if p.poll() is None:
                        p.kill()
            time.sleep(0.1)
    finally:
        for p in children.values():
            if p.poll() is None:                 # an exception in the launcher: land them
                p.send_signal(signal.SIGINT)
        for p in children.values():
            try:
                p.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5.0)
        relay.stop()
        bridge.stop()
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.perf_counter() - wall0
    ends = {}
    for vid in ids:
        try:
            ends[vid] = json.loads((dirs[vid] / "vehicle.json").read_text())
        except (OSError, ValueError):
            ends[vid] = {"flight_status": None, "died": died.get(vid, "no vehicle.json")}
        ends[vid]["returncode"] = children[vid].returncode if vid in children else None
    status = _exit_status(ids, children, ends)
    for vid in ids:
        e = ends[vid]
        print(f"  {vid}: {e.get('flight_status') or e.get('died')}: "
              f"{e.get('flight_message', '')}")
    log = merge_logs(ids, dirs)
    if len(log) == 0 or any(not (log.data[:, COL["vehicle"]] == i).any()
                            for i in range(len(ids))):
        print("a companion flew no control tick: no merged log, metrics or plots written")
        return status if status != 0 else EXIT_REQUIREMENTS_FAILED
    summary = {"command": "fly", "sitl": True, "distributed": True,
               "inner_loop": mission.autopilot.inner_loop, "speed": speed,
               "wall_time_s": wall, "exit_status": status,
               "companions": ends, "relay": relay.stats(), "bridge": bridge.stats()}
    metrics, checks, plots = write_outputs(out, log, mission, plan, summary,
                                           plots=not opts.no_plots, completed=status == 0)
    ok = print_metrics_table(metrics, checks)
    print(f"wrote {out}/log.csv, summary.json, <vehicle>/mavlink-0.tlog"
          + (f" and {len(plots)} plots" if plots else ""))
    if status == 0 and not ok:
        return EXIT_REQUIREMENTS_FAILED
    return status


def _exit_status(ids, children, ends) -> int:
    """The first companion (mission order) whose flight did not complete; a companion that
    died is INTERNAL_ERROR (17), as the single process's exit when its controller fails."""
    for vid in ids:
        rc = children[vid].returncode if vid in children else None
        if rc is None:
            return 17
        if rc != 0:
            return rc if rc in _FLIGHT_CODES else 17
    return 0

