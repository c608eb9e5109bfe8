"""`companion campaign CAMPAIGN.yaml`: run (or resume) the campaign, then summarise it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from companion.campaign.results import read_rows
from companion.campaign.run import run_campaign
from companion.campaign.spec import load_campaign
from companion.campaign.summary import write_summary


def campaign_command(args) -> int:
    """Run `companion campaign`: fly what is not yet in the results, summarise, print the table."""
    spec = load_campaign(args.campaign)
    if getattr(args, "sitl", False):
        spec = dataclasses.replace(spec, sitl=True)
    if args.workers < 1:
        raise SystemExit("companion campaign: --workers must be >= 1")
    out = args.out if args.out is not None else Path("runs") / f"{spec.name}-campaign"
    run = run_campaign(spec, out, scheduler=args.scheduler, workers=args.workers,
                       progress=not args.quiet, max_flights=args.max_flights)
    rows = read_rows(run.results_path)
    write_summary(rows, out, plots=not args.no_plots)
    total = len(spec.flights())
    mode = "companion fly --sitl --lockstep" if spec.sitl else "in-process"
    print(f"campaign {spec.name} ({mode}): {len(rows)}/{total} flights in {run.results_path} "
          f"({run.flown} flown now on {run.workers} workers in {run.wall_s:.1f} s = "
          f"{run.flights_per_min:.1f} flights/min; {run.skipped} were done before)")
    print((out / "summary.md").read_text())
    return 0
