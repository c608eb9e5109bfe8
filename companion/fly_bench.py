"""`companion bench --only fly`: the MAVLink chain of `companion fly --sitl`, measured.

Prints (medians; nothing asserts a speed -- machines are noisy):

(a) field160 through MAVLink with the plant paced at ``--speed 10`` (and unpaced in lockstep):
    the achieved speed factor (vehicle seconds per wall second over the whole flight,
    pre-flight included) and whether the setpoint rate held (setpoints per second of
    *vehicle* time as they arrived at the plant, against the configured rate);
(b) setpoint period jitter in real time (speed 1) for 3, 10 and 20 vehicles: the wall-clock
    period between consecutive SET_ATTITUDE_TARGETs of one vehicle as the plant received them
    (p50, p99 and the p99 deviation from the nominal period), over a ~10 s take-off and hover.

(c), the control computation per vehicle per tick, is printed by ``bench_control``.
The plant runs as its own process (``python -m sim_bridge``), as ``companion fly --sitl`` does.
"""

from __future__ import annotations

import contextlib
import io
import statistics
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from companion.bench_missions import n_vehicle_mission
from companion.mission import load_mission
from companion.mission.schema import Mission
from companion.options import FlyOptions

if TYPE_CHECKING:                       # imported when a flight runs (the plant side with it)
    from companion.fly import FlyRun


@dataclass(frozen=True, slots=True)
class _BenchFlight:
    """One benchmark flight and what the benchmark reads of it."""

    run: FlyRun
    n_vehicles: int
    checks: tuple[int, int] | None      # requirement checks (passed, total); None: no log
    rate_hz: float                      # the configured setpoint rate


def _fly(mission_path: Path, *, speed: float | None, lockstep: bool = False,
         mission_duration_s: float | None = None) -> _BenchFlight:
    from companion.fly import fly_run

    mission = load_mission(mission_path)
    with tempfile.TemporaryDirectory(prefix="fly-bench-") as out:
        with contextlib.redirect_stderr(io.StringIO()):
            run = fly_run(mission, FlyOptions(sitl=True, lockstep=lockstep, speed=speed,
                                              quiet=True, no_plots=True),
                          Path(out), record_setpoint_arrivals=True,
                          mission_duration_s=mission_duration_s)
    return _BenchFlight(run=run, n_vehicles=len(mission.vehicles), checks=_checks(mission, run),
                        rate_hz=float(mission.transport.setpoint_rate_hz))


def _checks(mission: Mission, run: FlyRun) -> tuple[int, int] | None:
    """Count (passed, total) requirement checks of the flight's log, as `companion fly` does."""
    from companion.report import check_requirements, compute_metrics, mission_info_from_mission

    log, plan = run.recorder.log, run.plan
    if len(log) == 0:
        return None
    info = mission_info_from_mission(mission, takeoff_end_s=plan.takeoff_end_s,
                                     landing_start_s=plan.landing_start_s)
    checks = check_requirements(compute_metrics(log.to_arrays(), info))
    return sum(bool(c.passed) for c in checks), len(checks)


def _arrivals(flight: _BenchFlight) -> list[np.ndarray]:
    """Per vehicle: (k, 2) array of (wall s, sim s) arrival times at the plant."""
    stats = flight.run.bridge_stats or {}
    return [np.asarray(a, dtype=float).reshape(-1, 2)
            for a in stats.get("setpoint_arrivals_s", [])]


def _rate_vehicle_time(arr: np.ndarray) -> float:
    """Setpoints per second of vehicle time over the stream (first to last arrival)."""
    if len(arr) < 2:
        return float("nan")
    span = arr[-1, 1] - arr[0, 1]
    return (len(arr) - 1) / span if span > 0 else float("nan")


def bench_speed(mission_path: Path, repeats: int, speed: float = 10.0) -> None:
    """Print (a): achieved speed factor and setpoint rate, paced at ``speed`` and in lockstep."""
    for label, kw in ((f"paced --speed {speed:g}", dict(speed=speed)),
                      ("--lockstep (unpaced)", dict(speed=None, lockstep=True))):
        factors, rates, statuses, ok, passed = [], [], [], 0, []
        for _ in range(repeats):
            flight = _fly(mission_path, **kw)
            run = flight.run
            factors.append(run.vehicle_time_s / run.wall_time_s)
            per_vehicle = [_rate_vehicle_time(a) for a in _arrivals(flight)]
            rates.append(statistics.median(per_vehicle) if per_vehicle else float("nan"))
            statuses.append(run.result.status.name)
            ok += run.result.status.name == "COMPLETED"
            if flight.checks is not None:
                passed.append(f"{flight.checks[0]}/{flight.checks[1]}")
            rate_cfg = flight.rate_hz
        rate = statistics.median(rates)
        held = "held" if rate >= 0.97 * rate_cfg else "NOT held"
        print(f"  field160 MAVLink {label}: {statistics.median(factors):5.2f}x real time "
              f"(vehicle s / wall s, median of {repeats}); setpoints {rate:6.1f}/s of vehicle "
              f"time vs {rate_cfg:g} Hz configured: {held}; flights completed {ok}/{repeats}"
              + ("" if ok == repeats else f" ({', '.join(sorted(set(statuses)))})")
              + f", requirement checks passed {', '.join(passed) or '-'}")


def bench_jitter(mission_path: Path, counts=(3, 10, 20), duration_s: float = 10.0) -> None:
    """(b): setpoint period at the plant, real time, for several fleet sizes."""
    base = yaml.safe_load(Path(mission_path).read_text())
    with tempfile.TemporaryDirectory(prefix="fly-bench-missions-") as tmp:
        for n in counts:
            path = Path(tmp) / f"fleet{n}.yaml"
            path.write_text(yaml.safe_dump(n_vehicle_mission(base, n, duration_s + 10.0)))
            flight = _fly(path, speed=1.0, mission_duration_s=duration_s)
            run = flight.run
            nominal = 1.0 / flight.rate_hz
            periods, rates = [], []
            for arr in _arrivals(flight):
                if len(arr) < 10:
                    continue
                rates.append(_rate_vehicle_time(arr))
                periods.append(np.diff(arr[:, 0]))
            if not periods:
                print(f"  {n:3d} vehicles: no setpoints recorded "
                      f"({run.result.status.name}: {run.result.message})")
                continue
            dt = np.concatenate(periods) * 1e3
            dev = np.abs(dt - nominal * 1e3)
            print(f"  {n:3d} vehicles, real time: setpoint period p50 {np.percentile(dt, 50):5.2f}"
                  f" ms, p99 {np.percentile(dt, 99):5.2f} ms (|dev| p99 "
                  f"{np.percentile(dev, 99):5.2f} ms, max {dt.max():6.1f} ms; {len(dt)} periods), "
                  f"rate {statistics.median(rates):5.1f}/s; flight "
                  f"{run.result.status.name}, {run.vehicle_time_s / run.wall_time_s:.2f}x")


def bench_fly(mission_path: Path, repeats: int) -> None:
    """`companion bench --only fly` (a) and (b); about 3-4 minutes on 2 cores."""
    print("fly (MAVLink, sim_bridge in its own process):")
    bench_speed(mission_path, max(1, min(repeats, 3)))
    bench_jitter(mission_path)
