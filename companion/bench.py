"""`companion bench`: speed numbers, medians of several runs measured in one process.

Benchmarks print numbers; nothing here asserts a speed (machines are noisy).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import yaml

from companion.bench_missions import n_vehicle_mission
from companion.mission import load_mission, mission_from_dict
from companion.options import BenchOptions


def _median_runs(fn, repeats: int) -> list[float]:
    fn()  # warm-up: numba compile and caches
    return [fn() for _ in range(repeats)]


def bench_sim(mission_path: Path, repeats: int) -> None:
    """Print `companion sim`'s simulated seconds per wall second and vehicle-steps per second.

    For the mission as it is and with the paper's attitude AIFTSMC as the inner loop (the
    full paper law the speed target of issue 9 was set on), each with and without the log.
    """
    import dataclasses


    mission = load_mission(mission_path)
    ap = mission.autopilot
    variants = [(f"inner loop {ap.inner_loop}", mission)]
    if ap.inner_loop != "aiftsmc":
        variants.append(("inner loop aiftsmc (the paper's law)", dataclasses.replace(
            mission, autopilot=dataclasses.replace(ap, inner_loop="aiftsmc"))))
    for name, m in variants:
        for record in (True, False):
            _bench_sim_one(m, name, record, repeats)


def _bench_sim_one(mission, name: str, record: bool, repeats: int) -> None:
    from companion.sim.runner import run_sim

    results: list[tuple[float, ...]] = []

    def one() -> float:
        run = run_sim(mission, record=record)
        n = len(mission.vehicles)
        w = run.wall_time_s
        results.append((run.sim_time_s / w, run.physics_steps * n / w,
                        run.physics_wall_s / w, run.control_wall_s / w,
                        run.logging_wall_s / w,
                        1.0 - (run.physics_wall_s + run.control_wall_s
                               + run.logging_wall_s) / w))
        return results[-1][0]

    _median_runs(one, repeats)
    results = results[1:]
    speed = statistics.median(r[0] for r in results)
    steps = statistics.median(r[1] for r in results)
    label = "with per-tick log" if record else "control+physics only (no log)"
    print(f"sim {mission.name}, {name} [{label}]: {speed:6.1f}x real time, "
          f"{steps / 1e3:7.1f} k vehicle-steps/s (median of {repeats}; "
          f"{mission.autopilot.physics_rate_hz:g} Hz physics, {mission.control.rate_hz:g} Hz "
          f"control, {len(mission.vehicles)} vehicles)")
    phys, ctrl, logs, rest = (statistics.median(r[k] for r in results) for k in (2, 3, 4, 5))
    if phys + ctrl + logs > 0.0:
        print(f"    share of each tick's wall time (medians): physics {100 * phys:4.1f} %, "
              f"control {100 * ctrl:4.1f} %, logging {100 * logs:4.1f} %, "
              f"loop/other {100 * rest:4.1f} %")
    else:
        print("    share of each tick's wall time: not measured (no cycle counter on this CPU)")


def bench_scaling(mission_path: Path, repeats: int, counts=(3, 10, 30, 100),
                  duration_s: float = 10.0) -> None:
    """How the in-process cost grows with the number of vehicles."""
    from companion.sim.runner import run_sim

    base = yaml.safe_load(Path(mission_path).read_text())
    print(f"scaling (first {duration_s:g} s of the mission, no obstacles, per-tick log on):")
    ref = None
    for n in counts:
        mission = mission_from_dict(n_vehicle_mission(base, n, duration_s))
        walls = _median_runs(lambda m=mission: run_sim(m).wall_time_s, max(1, repeats // 2))
        wall = statistics.median(walls)
        steps = int(round(duration_s * mission.autopilot.physics_rate_hz)) * n
        per_vehicle = wall / n
        ref = ref or per_vehicle
        print(f"  {n:4d} vehicles: {duration_s / wall:7.1f}x real time, "
              f"{steps / wall / 1e3:7.1f} k vehicle-steps/s, wall per vehicle "
              f"{per_vehicle * 1e3:6.2f} ms ({per_vehicle / ref:4.2f}x of 3 vehicles)")


def bench_control(mission_path: Path, repeats: int) -> None:
    """Control computation per vehicle per tick [us] (guidance + AIFTSMC), in-process."""
    from companion.formation.agent import AgentState
    from companion.pilot import FormationPilot

    mission = load_mission(mission_path)
    pilot = FormationPilot(mission)
    states = {v.id: AgentState(0.0, list(v.start_enu_m), [0.0] * 3, [0.0] * 3)
              for v in mission.vehicles}
    pilot.reset(0.0, states)
    ticks = 2000

    def one():
        pilot.reset(0.0, states)
        t0 = time.perf_counter()
        for k in range(ticks):
            pilot.step(k * 0.01, states)
        return (time.perf_counter() - t0) / ticks / len(mission.vehicles) * 1e6

    us = statistics.median(_median_runs(one, repeats))
    print(f"control per vehicle per tick (APF shaper + AIFTSMC agent): {us:.1f} us (median)")

    import numpy as np

    rows = np.array([[*v.start_enu_m, 0.0, 0.0, 0.0] for v in mission.vehicles])

    def fast():
        pilot.reset(0.0, states)
        t0 = time.perf_counter()
        for k in range(ticks):
            pilot.step_rows(k * 0.01, rows)
        return (time.perf_counter() - t0) / ticks / len(mission.vehicles) * 1e6

    us = statistics.median(_median_runs(fast, repeats))
    print(f"control per vehicle per tick, compiled path of `companion sim` (step_rows, all "
          f"vehicles in one call): {us:.1f} us (median)")


def bench_plant(repeats: int) -> None:
    """Print the plant speed (``Fleet.step``, 3 hovering vehicles, 1 kHz) per inner loop.

    The loops are the paper's AIFTSMC on the eq. (1) plant and the PX4-faithful loop on the
    rigid-body plant.
    """
    from sim_bridge.autopilot.inner_loop import InnerLoopConfig
    from sim_bridge.dynamics.quadrotor import bench_fleet

    for kind in ("aiftsmc", "px4"):
        rate = bench_fleet(3, 10.0, repeats, InnerLoopConfig(kind=kind), verbose=False)
        print(f"plant [{kind}]: {rate / 1e3:8.1f} k vehicle-steps/s "
              f"(3 vehicles at {rate / 3e3:,.0f}x real time; median of {repeats})")


def bench_command(opts: BenchOptions) -> int:
    """Run `companion bench`: each part named in ``opts.only`` in turn; return the exit code."""
    parts = opts.only
    if "sim" in parts:
        bench_sim(opts.mission, opts.repeats)
    if "plant" in parts:
        bench_plant(opts.repeats)
    if "control" in parts:
        bench_control(opts.mission, opts.repeats)
    if "scaling" in parts:
        bench_scaling(opts.mission, opts.repeats)
    if "bridge" in parts:
        from sim_bridge.bench import run_bench

        run_bench()
    if "fly" in parts:
        from companion.fly_bench import bench_fly

        bench_fly(opts.mission, opts.repeats)
    return 0
