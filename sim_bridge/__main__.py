"""``python -m sim_bridge``: run N emulated PX4 vehicles (or ``--bench``).

Examples::

    python -m sim_bridge --vehicles 3          # PX4 SITL ports: clients udpin:0.0.0.0:14540+i
    python -m sim_bridge --vehicles 3 --speed 10 --lockstep
    companion sitl-config missions/field160.yaml -o field160-plant.json
    python -m sim_bridge --config field160-plant.json --speed 5
    python -m sim_bridge --bench

``companion fly --sitl`` runs it as a subprocess with ``--config`` (the plant configuration it
wrote for the mission, ports and lockstep included), ``--ready-file``, ``--stats-file`` and
``--parent-pid``.  Options given on the command line override the configuration file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import signal
import sys
import threading
import time

from flightcore.errors import ConfigError
from sim_bridge.config import BridgeConfig, boot_yaws_enu_rad, load_config_file


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim_bridge", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicles", type=int, default=None, help="number of vehicles (default 1)")
    p.add_argument("--speed", type=float, default=None,
                   help="simulated seconds per wall second (default 1; 0 or inf: as fast as "
                        "possible)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance each control period only when every streaming vehicle's "
                        "setpoint arrived")
    p.add_argument("--lockstep-period", type=float, default=None, metavar="S",
                   help="control period the lockstep waits on (default 0.01)")
    p.add_argument("--lockstep-timeout", type=float, default=None, metavar="S",
                   help="wall seconds to wait for a period's setpoints (default 0.25)")
    p.add_argument("--lockstep-strict", action="store_true",
                   help="with --lockstep: wait for every vehicle from the first period on "
                        "(one client paces the whole run; it must stream in every phase)")
    p.add_argument("--lockstep-start-timeout", type=float, default=None, metavar="S",
                   help="strict lockstep: wall seconds to wait for each vehicle's first "
                        "setpoint (default 60)")
    p.add_argument("--tick", type=float, default=None, metavar="S",
                   help="autopilot/telemetry tick [sim s] (default 0.005)")
    p.add_argument("--base-port", type=int, default=None,
                   help="vehicle i binds BASE+i (default as PX4: 14580)")
    p.add_argument("--remote-base-port", type=int, default=None,
                   help="vehicle i sends to REMOTE+i (PX4: 14540; clients bind it)")
    p.add_argument("--remote-host", default=None, help="where vehicles send (default 127.0.0.1)")
    p.add_argument("--bind-host", default=None,
                   help="address the vehicle ports bind (default 0.0.0.0)")
    p.add_argument("--gcs-port", type=int, default=None,
                   help="GCS link target port (default 14550); 0 disables")
    p.add_argument("--gcs-base-port", type=int, default=None,
                   help="GCS link local port base (default as PX4: 18570)")
    p.add_argument("--sysid-base", type=int, default=None)
    p.add_argument("--home", type=float, nargs=3, metavar=("LAT", "LON", "ALT"), default=None)
    p.add_argument("--inner-loop", choices=("aiftsmc", "px4", "px4_pid"), default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--estimator", choices=("auto", "ekf", "ideal"), default=None,
                   help="state estimate in the telemetry: ekf = PX4-EKF-like errors (PX4's "
                        "attitude control uses it too), ideal = truth; auto (default): ekf "
                        "for the px4 inner loop")
    p.add_argument("--boot-ready", type=float, default=None, metavar="S",
                   help="simulated seconds until preflight checks pass (default as PX4 SITL: "
                        "3 s)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="PX4 parameter override for every vehicle (repeatable)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="plant configuration (JSON; vehicles, start points, wind, home, "
                        "airframe): `companion sitl-config MISSION -o FILE` writes it for a "
                        "mission")
    p.add_argument("--mission", default=None, help=argparse.SUPPRESS)  # removed: a clear error
    p.add_argument("--boot-heading", default=None, metavar="north|DEG",
                   help="heading every vehicle boots with: north (as PX4 SIH; the default "
                        "without --config) or a compass heading in degrees (0 = North, "
                        "90 = East); default with --config: the file's start_yaw_rad")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds")
    p.add_argument("--stats", action="store_true", help="print rx/tx counters on exit")
    p.add_argument("--stats-file", default=None, metavar="PATH",
                   help="write sim/wall time, lockstep timeouts and counters as JSON on exit")
    p.add_argument("--record-setpoint-arrivals", action="store_true",
                   help="with --stats-file: each accepted setpoint's arrival (wall s, sim s)")
    p.add_argument("--ready-file", default=None, metavar="PATH",
                   help="write the bound ports as JSON once every socket is bound")
    p.add_argument("--parent-pid", type=int, default=None, metavar="PID",
                   help="stop when process PID is no longer this process's parent")
    p.add_argument("--signing-key-file", default=None, metavar="PATH",
                   help="MAVLink 2 signing: key every vehicle with this 32-byte key (raw, or 64 "
                        "hex digits; owner-only permissions); then only correctly signed "
                        "packets are accepted and everything sent is signed")
    p.add_argument("--signing-accept-setup", action="store_true",
                   help="let an unkeyed vehicle take its key from the first SETUP_SIGNING it is "
                        "sent (PX4 accepts that on USB only: use on a trusted link)")
    p.add_argument("--control-port", type=int, default=None, metavar="PORT",
                   help="fault injection: accept {\"reboot\": I, \"silent_s\": S} on "
                        "127.0.0.1:PORT (0: a free port, reported in --ready-file); see "
                        "python -m sim_bridge.faultproxy")
    p.add_argument("--bench", action="store_true",
                   help="measure speed factor and real-time capacity")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _param_overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--param {item!r}: expected NAME=VALUE")
        out[name.strip()] = float(value)
    return out


#: command-line option -> BridgeConfig field, applied over the configuration file when given
_OVERRIDES = (("lockstep_period", "lockstep_period_s"), ("lockstep_timeout", "lockstep_timeout_s"),
              ("lockstep_start_timeout", "lockstep_start_timeout_s"),
              ("base_port", "local_base_port"), ("remote_base_port", "remote_base_port"),
              ("remote_host", "remote_host"), ("bind_host", "bind_host"),
              ("gcs_base_port", "gcs_local_base_port"), ("boot_ready", "boot_ready_s"),
              ("sysid_base", "sysid_base"), ("seed", "seed"), ("tick", "tick_s"),
              ("inner_loop", "inner_loop"), ("estimator", "estimator"))

MISSION_REMOVED = ("--mission: sim_bridge no longer reads mission files; write the plant "
                   "configuration of a mission with `companion sitl-config MISSION -o "
                   "plant.json` and pass --config plant.json")


def config_from_args(args) -> BridgeConfig:
    """Build the plant configuration: ``--config`` (or the defaults), then the options given."""
    if args.mission:
        raise ConfigError("--mission", MISSION_REMOVED.split(": ", 1)[1])
    base = load_config_file(args.config) if args.config else None
    kw: dict = base.to_dict() if base is not None else {}
    if args.vehicles is not None:
        if base is not None and base.n_vehicles != args.vehicles:
            raise SystemExit(f"--vehicles {args.vehicles} disagrees with the configuration's "
                             f"{base.n_vehicles} vehicles")
        kw["n_vehicles"] = args.vehicles
    n = kw.setdefault("n_vehicles", 1)
    if args.boot_heading is not None:
        if str(args.boot_heading).strip().lower() == "mission":
            raise SystemExit("--boot-heading mission: the mission's headings are in the "
                             "configuration `companion sitl-config --boot-heading mission` "
                             "writes; pass that with --config")
        kw["start_yaw_rad"] = boot_yaws_enu_rad(args.boot_heading, [0.0] * n)
    if args.speed is not None:
        kw["speed"] = args.speed if args.speed > 0 else math.inf
    if args.home:
        kw["home_lat_deg"], kw["home_lon_deg"], kw["home_alt_amsl_m"] = args.home
    if args.gcs_port is not None:
        kw["gcs_remote_port"] = args.gcs_port or None
    for flag in ("lockstep", "lockstep_strict", "record_setpoint_arrivals"):
        if getattr(args, flag):
            kw[flag] = True
    for opt, key in _OVERRIDES:
        value = getattr(args, opt)
        if value is not None:
            kw[key] = value
    if args.sysid_base is not None:
        kw["sysids"] = None                 # --sysid-base numbers the vehicles from there
    if args.signing_accept_setup:
        kw["signing_accept_setup"] = True
    if args.control_port is not None:
        kw["control_port"] = args.control_port
    params = dict(kw.get("params") or {})
    params.update(_param_overrides(args.param))
    kw["params"] = params
    cfg = BridgeConfig.from_dict(kw, args.config or "options")
    if args.signing_key_file:               # the key comes from its file, never from JSON
        from flightcore.signing import load_signing_key
        cfg = dataclasses.replace(cfg, signing_key=load_signing_key(args.signing_key_file))
    return cfg


def _write_json_atomic(path: str, data) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(data, f)
    os.replace(tmp, path)


def _watch_parent(pid: int, stop: threading.Event) -> None:
    """Stop the loop when ``pid`` is gone (this process was re-parented).

    A bridge started by ``companion fly --sitl`` thus never outlives the companion, even after
    a SIGKILL.
    """
    while not stop.wait(0.25):
        if os.getppid() != pid:
            stop.set()


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m sim_bridge``: the plant until SIGTERM or its duration; return the exit code.

    Exit 2 for a bad configuration, 1 when a port cannot be bound, 0 otherwise.
    """
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.bench:
        from sim_bridge.bench import bench
        bench()
        return 0
    try:
        cfg = config_from_args(args)
    except ValueError as err:          # SigningKeyError is a ValueError too
        print(f"sim_bridge: {err}", file=sys.stderr)
        return 2
    from sim_bridge import kernels
    from sim_bridge.bridge import SimBridge
    bridge = SimBridge(cfg)
    cold = not kernels.cache_is_warm()
    if cold:
        print(f"compiling plant kernels, first run only, ~{kernels.FIRST_COMPILE_ESTIMATE_S} s "
              f"or more (cache: {kernels.cache_dir()})", flush=True)
    t_open = time.perf_counter()
    try:
        bridge.open()
    except OSError as err:
        print(f"sim_bridge: {err}", file=sys.stderr)
        return 1
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if args.parent_pid is not None:
        threading.Thread(target=_watch_parent, args=(args.parent_pid, stop), daemon=True,
                         name="parent-watch").start()
    if cold:
        print(f"plant kernels compiled in {time.perf_counter() - t_open:.0f} s", flush=True)
    for i, ports in enumerate(bridge.ports()):
        print(f"vehicle {i}: sysid {cfg.sysid(i)}, binds {ports['offboard_local']}, "
              f"sends to {cfg.remote_host}:{ports['offboard_remote']} "
              f"(client: udpin:0.0.0.0:{ports['offboard_remote']})", flush=True)
    print(f"inner loop {cfg.inner_loop}, estimate {cfg.estimator_kind()}", flush=True)
    if cfg.signing_key is not None:
        print(f"signing: every vehicle keyed ({cfg.signing_key}); unsigned packets rejected",
              flush=True)
    elif cfg.signing_accept_setup:
        print("signing: vehicles take their key from SETUP_SIGNING", flush=True)
    print(f"speed {cfg.speed:g}x{', lockstep' if cfg.lockstep else ''}"
          f"{' (strict)' if cfg.lockstep and cfg.lockstep_strict else ''}; Ctrl-C to stop",
          flush=True)
    if args.ready_file:
        _write_json_atomic(args.ready_file, {"pid": os.getpid(), "ports": bridge.ports(),
                                             "sysids": [cfg.sysid(i)
                                                        for i in range(cfg.n_vehicles)],
                                             "inner_loop": cfg.inner_loop,
                                             "estimator": cfg.estimator_kind(),
                                             "control_port": bridge.control_port()})
    t0 = time.perf_counter()
    try:
        bridge.run(duration_s=args.duration, stop_event=stop)
    except KeyboardInterrupt:
        pass
    finally:
        wall = time.perf_counter() - t0
        bridge.close()
        print(f"simulated {bridge.t_s:.1f} s in {wall:.1f} s wall "
              f"({bridge.t_s / max(wall, 1e-9):.2f}x)", flush=True)
        if args.stats:
            print(json.dumps(bridge.stats(), indent=1, sort_keys=True))
        if args.stats_file:
            data = {"sim_time_s": bridge.t_s, "wall_time_s": wall,
                    "reboots": bridge.reboots,
                    "lockstep_timeouts": bridge.lockstep_timeouts,
                    "ticks_behind": bridge.ticks_behind, "stats": bridge.stats(),
                    "payload_records": bridge.payload_records(),
                    "plant": bridge.plant_report()}
            if bridge.setpoint_arrivals is not None:
                data["setpoint_arrivals_s"] = bridge.setpoint_arrivals
            _write_json_atomic(args.stats_file, data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
