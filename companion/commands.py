"""The `check`, `sim`, `fly` and `sitl-config` sub-commands.

Each goes argument handling -> library calls -> output.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from companion.exit_codes import EXIT_OK, EXIT_REQUIREMENTS_FAILED
from companion.mission import load_mission
from companion.mission.schema import Mission
from companion.options import FlyOptions, MissionOverrides, SimOptions, SitlConfigOptions
from companion.report.outputs import write_outputs

#: `companion sim`'s one-time compile with an empty cache: every kernel of the loop (measured
#: ~60 s for field160 on this project's shared 2-core machine, 2026-12-17; 86 s before the
#: plant's rewrite and the kernels without reference counting).
SIM_FIRST_COMPILE_ESTIMATE_S = 60


def _out_dir(out: Path | None, mission: Mission, kind: str) -> Path:
    out = out if out is not None else Path("runs") / f"{mission.name}-{kind}"
    out.mkdir(parents=True, exist_ok=True)
    return out


def check_command(mission_path: Path) -> int:
    """Validate a mission and print what it would fly."""
    from companion.plan import build_flight_plan

    mission = load_mission(mission_path)
    plan = build_flight_plan(mission)
    cov = plan.coverage
    print(f"mission {mission.name!r} (schema v{mission.schema_version}) from {mission_path}: OK")
    for line in field_lines(mission):
        print(line)
    print(f"  coverage: {cov.n_lanes} lanes, spacing {cov.lane_spacing_m:.2f} m, heading "
          f"{math.degrees(cov.lane_direction_rad):.1f} deg, path {cov.length_m:.1f} m")
    print(f"  timeline: take-off 0-{plan.takeoff_end_s:.1f} s, coverage "
          f"{plan.coverage_start_s:.1f}-{plan.landing_start_s:.1f} s, landed by {plan.end_s:.1f} s")
    for v in mission.vehicles:
        off = mission.formation.offset_enu_m(v.id)
        src = ", ".join(f"{e.source_id} (w={e.weight:g})"
                        for e in mission.formation.sources_of(v.id))
        url = v.mavlink.url or "(from --connect / --sitl)"
        print(f"  {v.id:>6} {v.role:<8} start {list(v.start_enu_m)} offset {list(off)} "
              f"sysid {v.mavlink.system_id} {url}" + (f" hears {src}" if src else ""))
    for o in mission.obstacles:
        print(f"  obstacle {o.id}: centre {list(o.center_enu_m)} r {o.radius_m} m, "
              f"h {o.height_m} m, influence {o.influence_distance_m} m")
    print(f"  control: {mission.control.rate_hz:g} Hz position AIFTSMC, inner loop "
          f"{mission.autopilot.inner_loop} at {mission.autopilot.physics_rate_hz:g} Hz, "
          f"wind {mission.wind.model}")
    return EXIT_OK


def plan_command(mission_path: Path, out_dir: Path | None = None) -> int:
    """Write the operator's view of the plan: QGroundControl .plan files and GeoJSON."""
    from companion.export import write_plan_files
    from companion.plan import build_flight_plan

    mission = load_mission(mission_path)
    out = _out_dir(out_dir, mission, "plan")
    plan = build_flight_plan(mission)
    paths = write_plan_files(mission, out, plan)
    cov = plan.coverage
    print(f"mission {mission.name!r}: {cov.n_lanes} lanes in {max(1, len(cov.cells_enu_m))} "
          f"cell(s), heading {math.degrees(cov.lane_direction_rad):.1f} deg, path "
          f"{cov.length_m:.1f} m")
    for p in paths:
        print(f"  wrote {p}")
    for w in cov.warnings:
        print(f"  warning: {w}")
    return EXIT_OK


def field_lines(mission: Mission) -> list[str]:
    """Describe the field for `companion check`: shape, area (m^2 and ha), holes.

    For a field from a file also where it came from and the bound of its WGS-84 -> ENU
    conversion.
    """
    f = mission.field
    area = f.sprayable_area_m2
    holes = (f" minus {len(f.holes_enu_m)} hole(s) of {f.holes_area_m2:.1f} m^2 (no-fly, "
             f"no-spray): sprayable area {area:.1f} m^2 = {area / 10_000.0:.4f} ha"
             if f.holes_enu_m else "")
    lines = [f"  field: {len(f.boundary_enu_m)} vertices, area {f.area_m2:.1f} m^2 = "
             f"{f.area_m2 / 10_000.0:.4f} ha{holes}, working height {f.working_height_m} m, "
             f"swath {f.swath_width_m} m"]
    src = f.source
    if src is not None:
        lines.append(f"  field file: {src.file} ({src.format}), {src.feature}, WGS-84 -> mission "
                     f"ENU with pymap3d at ({f.geodetic_origin.lat_deg:.7f}, "
                     f"{f.geodetic_origin.lon_deg:.7f}, {f.geodetic_origin.alt_amsl_m:g} m)")
        lines.append(f"  conversion error bound: {src.conversion_error_m * 1000:.3f} mm "
                     f"horizontal (tangent plane vs WGS-84 geodesics), ground up to "
                     f"{src.ground_drop_m * 1000:.3f} mm below the plane, flight-path frame "
                     f"(companion.frames) within {src.flight_frame_difference_m * 1000:.3f} mm")
    return lines


def sim_command(opts: SimOptions) -> int:
    """Fly the mission in-process and report."""
    from companion.report.console import SimProgress, print_metrics_table
    from companion.sim.runner import run_sim

    mission = opts.overrides.apply(load_mission(opts.mission))
    out = _out_dir(opts.out, mission, "sim")
    from companion.plan import build_flight_plan
    total = build_flight_plan(mission).end_s
    from companion.kernels import cache_dir, is_cached
    from companion.sim.tick_loop import run_ticks

    if not opts.quiet and not is_cached(run_ticks):
        print(f"compiling the sim loop, first run only, ~{SIM_FIRST_COMPILE_ESTIMATE_S} s or "
              f"more (cache: {cache_dir()})", file=sys.stderr, flush=True)
    if opts.quiet:
        run = run_sim(mission, control_rate_hz=opts.control_rate_hz)
    else:
        with SimProgress(total, label=f"{mission.name} sim") as prog:
            run = run_sim(mission, control_rate_hz=opts.control_rate_hz, progress=prog)
    extra = {"command": "sim", "inner_loop": mission.autopilot.inner_loop,
             "control_rate_hz": run.control_rate_hz,
             "physics_rate_hz": run.physics_rate_hz, "sim_time_s": run.sim_time_s,
             "wall_time_s": run.wall_time_s,
             "speed_factor": run.sim_time_s / max(run.wall_time_s, 1e-9)}
    metrics, checks, plots = write_outputs(out, run.log, mission, run.plan, extra,
                                           plots=not opts.no_plots)
    ok = print_metrics_table(metrics, checks)
    print(f"simulated {run.sim_time_s:.1f} s in {run.wall_time_s:.2f} s wall "
          f"({extra['speed_factor']:.0f}x real time); wrote {out}/log.csv, summary.json"
          + (f" and {len(plots)} plots" if plots else ""))
    return EXIT_OK if ok else EXIT_REQUIREMENTS_FAILED


def fly_command(mission_path: Path, out_dir: Path | None, overrides: MissionOverrides,
                opts: FlyOptions) -> int:
    """Fly the mission through MAVLink."""
    from companion.distributed.vehicle_companion import check_vehicle_options
    from companion.fly import fly_mission

    mission = overrides.apply(load_mission(mission_path))
    check_vehicle_options(mission, opts.vehicle, opts.connect, opts.peers, sitl=opts.sitl,
                          distributed=opts.distributed)
    if opts.distributed:
        from companion.distributed.launcher import check_distributed_options, fly_distributed

        check_distributed_options(mission, opts)
        return fly_distributed(mission, mission_path, overrides, opts,
                               _out_dir(out_dir, mission, "fly-distributed"))
    for flag, val in (("--kill-companion", opts.kill_companion),
                      ("--peer-drop", opts.peer_drop)):
        if val is not None:
            from companion.errors import MissionError
            raise MissionError(flag, "needs --sitl --distributed")
    if opts.vehicle is not None:
        from companion.distributed.vehicle_companion import VehicleOptions, fly_vehicle

        assert opts.connect is not None and opts.peers is not None
        vo = VehicleOptions(opts.vehicle, opts.connect[0], opts.peers,
                            fleet_clock=opts.fleet_clock, speed=opts.speed,
                            mission_duration_s=opts.mission_duration_s,
                            land_after_s=opts.land_after_s,
                            die_at_mission_s=opts.die_at_mission_s,
                            setpoint_rate_hz=opts.setpoint_rate_hz, quiet=opts.quiet)
        return fly_vehicle(mission, vo, _out_dir(out_dir, mission, f"fly-{opts.vehicle}"))
    if opts.mission_duration_s is not None:
        from companion.errors import MissionError
        raise MissionError("--mission-duration-s", "only with --vehicle or --distributed")
    return fly_mission(mission, opts, _out_dir(out_dir, mission, "fly"))


def sitl_config_command(opts: SitlConfigOptions) -> int:
    """Write the sim_bridge configuration of the mission (`python -m sim_bridge --config`)."""
    from companion.plant import bridge_config_for, url_base_port

    mission = opts.overrides.apply(load_mission(opts.mission))
    fields = {}
    port = url_base_port(mission)
    if port is not None:
        fields["remote_base_port"] = port
    cfg = bridge_config_for(mission, boot_heading=opts.boot_heading, **fields)
    text = json.dumps(cfg.to_dict(), indent=1) + "\n"
    if opts.output is None:
        sys.stdout.write(text)
    else:
        opts.output.write_text(text)
        print(f"wrote {opts.output}: {cfg.n_vehicles} vehicles, sysids "
              f"{[cfg.sysid(i) for i in range(cfg.n_vehicles)]}, clients bind "
              f"{cfg.remote_base_port}..{cfg.remote_base_port + cfg.n_vehicles - 1}",
              file=sys.stderr)
    return EXIT_OK
