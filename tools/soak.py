"""Soak: fly field160 again and again in one process, with link faults drawn at random.

It flies until the flights add up to the asked vehicle time, then reports that nothing was lost
and nothing grew.

    python tools/soak.py --vehicle-minutes 60 --speed 10        # the issue's hour
    python tools/soak.py --vehicle-minutes 5 --speed 10         # the short version
    python tools/soak.py --vehicle-minutes 60 --lockstep        # no faults, load-proof

``--lockstep`` flies ``--sitl --lockstep`` instead: the plant steps only with the companion's
setpoints, so a starved machine slows the soak down instead of failing its flights -- but the
fault proxy cannot sit on a lockstep link (the plant would wait out every lost setpoint), so
those flights meet no link faults.

Every flight is ``companion fly missions/field160.yaml --sitl --speed S --link-faults SPEC``
run through :func:`companion.fly.fly_run` in *this* process (the plant is a fresh child process
each time), so a leak in the companion -- memory, sockets, files, threads -- accumulates here.
Per flight: the fault spec, the outcome, the log rows the recorder holds (expected) against the
rows written to log.csv (read back), formation RMS and separation, and from the flight's
.tlogs whether every vehicle ended disarmed on the ground (none left armed, none disarmed in
the air).  At the start, after the
first flight (kernels loaded, caches warm) and at the end: resident memory, open file
descriptors and threads.  One summary file: ``<out>/soak-summary.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# Faults a flight may meet (one drawn per flight, with its own seed).  Severities that a
# healthy link can live with, and some it cannot (the flight must then land safely).
FAULTS = ["seed={s}", "loss=5,jitter=20,seed={s}", "loss=15,seed={s}", "dup=10,seed={s}",
          "reorder=5,seed={s}", "burst=10/0.5,seed={s}", "down.loss=30,seed={s}",
          "latency=30,jitter=30,seed={s}", "outage=20+0.5,seed={s}", "outage=20+3,seed={s}",
          "reboot=20@1/0.5,seed={s}"]


def _process_usage() -> dict:
    rss_kb = 0
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            rss_kb = int(line.split()[1])
    return {"rss_mb": round(rss_kb / 1024.0, 1), "open_fds": len(os.listdir("/proc/self/fd")),
            "threads": threading.active_count()}


def _fly_once(k: int, spec: str | None, speed: float, out: Path, lockstep: bool = False) -> dict:
    from companion.fly import fly_run
    from companion.mission import load_mission
    from companion.offboard.runner import ExitStatus
    from companion.options import FlyOptions
    from companion.report import TickLog
    from companion.report.outputs import write_outputs
    from companion.report.vehicle_end_states import vehicle_end_states

    mission = load_mission(ROOT / "missions" / "field160.yaml")
    args = FlyOptions(sitl=True, lockstep=lockstep, speed=speed, quiet=True, no_plots=True,
                      link_faults=spec)
    t0 = time.monotonic()
    run = fly_run(mission, args, out)
    result, recorder = run.result, run.recorder
    expected = len(recorder.log)
    written = 0
    row = {"flight": k, "spec": spec, "status": result.status.name, "message": result.message,
           "mission_time_s": round(result.mission_time_s, 2),
           "vehicle_time_s": round(run.vehicle_time_s, 2), "wall_s": 0.0,
           "rows_expected": expected}
    if expected:
        metrics, checks, _ = write_outputs(out, recorder.log, mission, run.plan,
                                           run.summary, plots=False,
                                           completed=result.status is ExitStatus.COMPLETED)
        written = len(TickLog.from_csv(out / "log.csv"))
        worst = max((metrics.formation[f][ax].rms_m for f in metrics.follower_ids
                     for ax in metrics.formation[f]), default=None)
        row.update(checks_passed=sum(bool(c.passed) for c in checks), checks=len(checks),
                   worst_formation_rms_m=worst, min_separation_m=metrics.min_separation_m)
    row["rows_written"] = written
    ends = vehicle_end_states(out)
    row.update(vehicles_safe=ends.safe, safety_detail=ends.detail, ever_armed=ends.ever_armed)
    row["wall_s"] = round(time.monotonic() - t0, 1)
    return row


def run_soak(vehicle_minutes: float, speed: float, seed: int, out: Path, keep: bool = False,
             command: str = "", lockstep: bool = False) -> dict:
    """Fly until the flights add up to *vehicle_minutes*; return the summary.

    The summary is also written to ``<out>/soak-summary.json``.
    """
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    usage = {"start": _process_usage()}
    flights: list[dict] = []
    vehicle_s = 0.0
    t0 = time.monotonic()
    k = 0
    while vehicle_s < 60.0 * vehicle_minutes:
        spec = None if lockstep else rng.choice(FAULTS).format(s=rng.randrange(1000))
        flight_out = out / f"flight-{k:03d}"
        row = _fly_once(k, spec, speed, flight_out, lockstep)
        flights.append(row)
        vehicle_s += row["vehicle_time_s"]
        row["usage_after"] = _process_usage()
        if k == 0:
            usage["after_first_flight"] = row["usage_after"]
        print(f"[{time.strftime('%H:%M:%S')}] flight {k}: {spec}: {row['status']}, "
              f"{row['rows_written']}/{row['rows_expected']} rows, "
              f"{'safe' if row['vehicles_safe'] else 'UNSAFE: ' + row['safety_detail']}, "
              f"{vehicle_s / 60:.1f}/{vehicle_minutes:g} vehicle min, "
              f"{_process_usage()}", flush=True)
        if not keep:
            shutil.rmtree(flight_out, ignore_errors=True)
        k += 1
        # the summary so far after every flight: a soak cut short still says what it flew
        _summary(command, speed, seed, flights, vehicle_s, t0, usage, out, done=False,
                 lockstep=lockstep)
        if row["status"] == "INTERRUPTED":     # Ctrl-C / SIGTERM ended the flight: stop here
            break
    usage["end"] = _process_usage()
    return _summary(command, speed, seed, flights, vehicle_s, t0, usage, out, done=True,
                    lockstep=lockstep)


def _summary(command: str, speed: float, seed: int, flights: list[dict], vehicle_s: float,
             t0: float, usage: dict, out: Path, done: bool, lockstep: bool = False) -> dict:
    outcomes: dict[str, int] = {}
    for f in flights:
        outcomes[f["status"]] = outcomes.get(f["status"], 0) + 1
    summary = {
        "command": command, "finished": done, "lockstep": lockstep,
        "speed": None if lockstep else speed, "seed": seed,
        "flights": len(flights),
        "vehicle_time_s": round(vehicle_s, 1), "wall_time_s": round(time.monotonic() - t0, 1),
        "outcomes": outcomes,
        "flights_flown": sum(1 for f in flights if f["rows_expected"]),
        "rows_expected": sum(f["rows_expected"] for f in flights),
        "rows_written": sum(f["rows_written"] for f in flights),
        "flights_with_lost_rows": [f["flight"] for f in flights
                                   if f["rows_written"] != f["rows_expected"]],
        "flights_unsafe": [f["flight"] for f in flights if not f["vehicles_safe"]],
        "usage": usage, "per_flight": flights}
    (out / "soak-summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary


def main(argv: list[str] | None = None) -> int:
    """Run the soak; exit 1 if a flight lost log rows or left a vehicle unsafe."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--vehicle-minutes", type=float, default=60.0,
                   help="stop once the flights' vehicle time adds up to this")
    p.add_argument("--speed", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "soak")
    p.add_argument("--keep", action="store_true", help="keep every flight's directory")
    p.add_argument("--lockstep", action="store_true",
                   help="lockstep flights (no link faults: see the module docstring)")
    args = p.parse_args(argv)
    command = " ".join(["python", "tools/soak.py"] + (argv if argv is not None
                                                      else sys.argv[1:]))
    summary = run_soak(args.vehicle_minutes, args.speed, args.seed, args.out, args.keep,
                       command, lockstep=args.lockstep)
    print(json.dumps({k: v for k, v in summary.items() if k != "per_flight"}, indent=1))
    return 0 if not (summary["flights_with_lost_rows"] or summary["flights_unsafe"]) else 1


if __name__ == "__main__":
    sys.exit(main())
