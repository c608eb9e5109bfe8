"""`companion` command line: sim, check, plan, fly, bench, campaign, sitl-config.

Library code raises; only this module turns errors into messages and exit codes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from companion.exit_codes import EXIT_MISSION_ERROR, EXIT_OK, EXIT_REQUIREMENTS_FAILED, EXIT_USAGE  # noqa: F401 - re-exported
from companion.mission.schema import LAWS
from companion.options import (
    BENCH_PARTS,
    BenchOptions,
    FlyOptions,
    MissionOverrides,
    SimOptions,
    SitlConfigOptions,
)
from flightcore.errors import FlightError


def _boot_heading(text: str) -> str:
    """``--boot-heading``: north, mission or a finite compass heading in degrees."""
    from sim_bridge.config import boot_yaws_enu_rad

    try:
        boot_yaws_enu_rad(text, [0.0])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _add_inner_loop(p: argparse.ArgumentParser) -> None:
    p.add_argument("--inner-loop", choices=("px4", "aiftsmc", "px4_pid"), default=None,
                   help="override autopilot.inner_loop of the mission (the simulated "
                        "autopilot: px4 = PX4's attitude/rate control, the default; aiftsmc = "
                        "the paper's attitude AIFTSMC); the mission file stays unchanged")
    p.add_argument("--estimator", choices=("auto", "ekf", "ideal"), default=None,
                   help="override autopilot.estimator of the mission (simulated autopilot's "
                        "state estimate: ekf = PX4-EKF-like errors, ideal = truth, auto = ekf "
                        "for the px4 inner loop)")
    p.add_argument("--law", choices=LAWS, default=None,
                   help="override control.law of the mission (the position law, "
                        "docs/campaign.md; px4_position: PX4's own position controller fed "
                        "SET_POSITION_TARGET_LOCAL_NED)")


def _add_sim(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="fly a mission in-process (no MAVLink) and report metrics")
    p.add_argument("mission", type=Path)
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default runs/<mission name>-sim)")
    p.add_argument("--control-rate-hz", type=float, default=None,
                   help="override control.rate_hz of the mission")
    _add_inner_loop(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress display")


def _add_check(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate a mission and print what it would fly")
    p.add_argument("mission", type=Path)


def _add_plan(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="write the planned lanes and the field as QGroundControl "
                                    ".plan files (survey + geofence) and GeoJSON")
    p.add_argument("mission", type=Path)
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default runs/<mission name>-plan)")


def _add_fly(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a mission through MAVLink (PX4, PX4 SITL or --sitl)")
    p.add_argument("mission", type=Path)
    p.add_argument("--sitl", action="store_true",
                   help="start the built-in sim_bridge plant for the mission's vehicles")
    p.add_argument("--connect", action="append", default=None, metavar="URL",
                   help="connection string per vehicle, in mission order "
                        "(e.g. udpin:0.0.0.0:14540); overrides vehicles[].mavlink.url")
    p.add_argument("--speed", type=float, default=None,
                   help="with --sitl: simulated-time factor of the plant (default 1; with "
                        "--lockstep: as fast as possible, K caps it; 0: unpaced)")
    p.add_argument("--lockstep", action="store_true",
                   help="with --sitl: the plant advances each control period only when every "
                        "vehicle's setpoint for it arrived (deterministic, as fast as possible)")
    p.add_argument("--sitl-thread", action="store_true",
                   help="with --sitl: run the plant in a thread of this process instead of a "
                        "separate `python -m sim_bridge` process (slower above ~2x)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default runs/<mission name>-fly)")
    p.add_argument("--setpoint-rate-hz", type=float, default=None)
    _add_inner_loop(p)
    p.add_argument("--boot-heading", default="north", metavar="north|mission|DEG",
                   type=_boot_heading,
                   help="with --sitl: heading the vehicles boot with (are put down with): "
                        "north (default, as PX4 SIH), mission (vehicles[].start_yaw_deg) or a "
                        "compass heading in degrees (0 = North, 90 = East)")
    p.add_argument("--signing-key-file", type=Path, default=None, metavar="PATH",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex digits, owner-only "
                        "permissions); overrides transport.signing_key_file: every message sent "
                        "is signed; with --sitl the plant is keyed with it too")
    p.add_argument("--provision-signing", action="store_true",
                   help="send each vehicle SETUP_SIGNING with the key before anything else and "
                        "fly only once it signs with it (a trusted link only: the key crosses "
                        "it in clear; PX4 takes it over USB only)")
    p.add_argument("--link-faults", default=None, metavar="SPEC",
                   help="with --sitl (paced): put sim_bridge.faultproxy between the companion "
                        "and the plant, e.g. 'loss=5,jitter=20', 'down.loss=30', "
                        "'outage=30+2', 'reboot=40@1' (python -m sim_bridge.faultproxy --help)")
    p.add_argument("--gcs-port", type=int, default=None, metavar="PORT",
                   help="with --sitl: the plant also sends each vehicle's telemetry to "
                        "127.0.0.1:PORT, for QGroundControl (it listens on 14550)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true")
    _add_distributed(p)


def _add_distributed(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("one companion per drone (docs/deployment.md section 8)")
    g.add_argument("--vehicle", default=None, metavar="ID",
                   help="fly only this mission vehicle, with its autopilot on the one "
                        "--connect URL and the other companions on --peers")
    g.add_argument("--peers", default=None, metavar="URL",
                   help="with --vehicle: MAVLink link to the other companions (e.g. "
                        "udpout:ROUTER:PORT of a mavlink-router forwarding between them)")
    g.add_argument("--fleet-clock", choices=("system", "vehicle"), default="system",
                   help="with --vehicle: the exchange's time stamps: the system clock "
                        "(GNSS-disciplined on every drone) or the vehicle's time_boot_ms "
                        "(one sim_bridge plant)")
    g.add_argument("--distributed", action="store_true",
                   help="with --sitl: one companion process per vehicle (--vehicle), wired "
                        "through a UDP relay on loopback; logs merged")
    g.add_argument("--mission-duration-s", type=float, default=None, metavar="S",
                   help="land after S s of mission time")
    g.add_argument("--land-after-s", type=float, default=None, metavar="S",
                   help="neighbour fault: land after S s of hold (default 5)")
    g.add_argument("--kill-companion", default=None, metavar="ID@T",
                   help="with --distributed, fault test: the companion of ID kills itself "
                        "(SIGKILL) at mission time T s")
    g.add_argument("--peer-drop", default=None, metavar="ID@T0-T1",
                   help="with --distributed, fault test: the relay delivers nothing to ID "
                        "from mission time T0 to T1 s (the leader's T_MISSION)")
    g.add_argument("--die-at-mission-s", type=float, default=None, help=argparse.SUPPRESS)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="print speed benchmarks (medians of several runs)")
    p.add_argument("mission", type=Path, nargs="?", default=Path("missions/field160.yaml"))
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--only", choices=BENCH_PARTS,
                   action="append", default=None, help="run only these parts")


def _add_sitl_config(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sitl-config",
                       help="write the sim_bridge plant configuration of a mission (JSON), "
                            "for `python -m sim_bridge --config FILE`")
    p.add_argument("mission", type=Path)
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="file to write (default: standard output)")
    _add_inner_loop(p)
    p.add_argument("--boot-heading", default="north", metavar="north|mission|DEG",
                   type=_boot_heading,
                   help="heading the vehicles boot with: north (default, as PX4 SIH), mission "
                        "(vehicles[].start_yaw_deg) or a compass heading in degrees")


def _add_campaign(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo campaign: field conditions x position laws "
                                        "on Dask (docs/campaign.md)")
    p.add_argument("campaign", type=Path)
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default runs/<campaign name>-campaign); rerunning "
                        "into it flies only the flights it does not hold yet")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes of the local Dask cluster (default 2)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster (e.g. tcp://10.0.0.5:8786) instead")
    p.add_argument("--max-flights", type=int, default=None,
                   help="fly at most this many new flights, then summarise")
    p.add_argument("--sitl", action="store_true",
                   help="fly every work item as `companion fly --sitl --lockstep` (the "
                        "sim_bridge plant in its own process, MAVLink) instead of in-process")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    """Build the `companion` argument parser with every sub-command."""
    parser = argparse.ArgumentParser(
        prog="companion",
        description="Offboard formation-flight companion: APF guidance + AIFTSMC control, "
                    "streamed to PX4 as SET_ATTITUDE_TARGET.")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_sim(sub)
    _add_check(sub)
    _add_plan(sub)
    _add_fly(sub)
    _add_bench(sub)
    _add_sitl_config(sub)
    _add_campaign(sub)
    return parser


def _overrides(args: argparse.Namespace) -> MissionOverrides:
    return MissionOverrides(inner_loop=args.inner_loop, estimator=args.estimator,
                            law=args.law)


def _fly_options(args: argparse.Namespace) -> FlyOptions:
    return FlyOptions(
        sitl=args.sitl, connect=tuple(args.connect) if args.connect is not None else None,
        speed=args.speed, lockstep=args.lockstep, sitl_thread=args.sitl_thread,
        setpoint_rate_hz=args.setpoint_rate_hz, boot_heading=args.boot_heading,
        signing_key_file=args.signing_key_file, provision_signing=args.provision_signing,
        link_faults=args.link_faults, gcs_port=args.gcs_port, quiet=args.quiet,
        no_plots=args.no_plots, vehicle=args.vehicle, peers=args.peers,
        fleet_clock=args.fleet_clock, distributed=args.distributed,
        mission_duration_s=args.mission_duration_s, land_after_s=args.land_after_s,
        kill_companion=args.kill_companion, peer_drop=args.peer_drop,
        die_at_mission_s=args.die_at_mission_s)


def _run(args: argparse.Namespace) -> int:
    """Run the sub-command of ``args`` with typed options (:mod:`companion.options`)."""
    from companion import commands

    if args.command == "check":
        return commands.check_command(args.mission)
    if args.command == "plan":
        return commands.plan_command(args.mission, args.out)
    if args.command == "sim":
        return commands.sim_command(SimOptions(
            mission=args.mission, out=args.out, control_rate_hz=args.control_rate_hz,
            overrides=_overrides(args), no_plots=args.no_plots, quiet=args.quiet))
    if args.command == "fly":
        return commands.fly_command(args.mission, args.out, _overrides(args), _fly_options(args))
    if args.command == "campaign":
        from companion.campaign.command import campaign_command
        return campaign_command(args)
    if args.command == "bench":
        from companion.bench import bench_command
        return bench_command(BenchOptions(mission=args.mission, repeats=args.repeats,
                                          only=tuple(args.only or BENCH_PARTS)))
    if args.command == "sitl-config":
        return commands.sitl_config_command(SitlConfigOptions(
            mission=args.mission, output=args.output, overrides=_overrides(args),
            boot_heading=args.boot_heading))
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    """Run `companion`; errors print one line and return their exit code (companion.exit_codes)."""
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except FlightError as exc:      # CompanionError, and the plant's ConfigError (--sitl)
        print(f"companion {args.command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_MISSION_ERROR)
    except FileNotFoundError as exc:
        print(f"companion {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
