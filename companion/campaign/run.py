"""Run a campaign's flights on Dask: a local cluster by default, or ``--scheduler ADDRESS``.

Each work item is one independent flight (`companion.campaign.flight.run_flight`), so the
same campaign runs unchanged on any cluster whose workers have this package installed.
Finished flights are appended to ``flights.csv`` as they complete (`ResultsFile`); a rerun
after an interruption flies only the missing ones.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from companion.campaign.flight import run_flight
from companion.campaign.results import COLUMNS, SITL_COLUMNS, ResultsFile
from companion.campaign.spec import CampaignSpec


@dataclass(frozen=True, slots=True)
class CampaignRun:
    """What one :func:`run_campaign` call did: where the results are, flights flown, wall time."""

    results_path: Path
    flown: int                  # flights flown by this call
    skipped: int                # already in the results file
    wall_s: float
    workers: int

    @property
    def flights_per_min(self) -> float:
        """Flights flown by this call per minute of wall time (NaN if no time passed)."""
        return 60.0 * self.flown / self.wall_s if self.wall_s > 0 else float("nan")


def _client(scheduler: str | None, workers: int):
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    # one single-threaded process per worker: the flights are CPU-bound numba/Python
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0")    # any free port: no clash with others
    return Client(cluster), cluster


def run_campaign(spec: CampaignSpec, out_dir: Path, *, scheduler: str | None = None,
                 workers: int = 2, progress: bool = True, max_flights: int | None = None
                 ) -> CampaignRun:
    """Fly every flight of ``spec`` not yet in ``out_dir/flights.csv``.

    ``max_flights``: stop after this many new flights (to run a campaign in slices).
    """
    from distributed import as_completed

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = ResultsFile(out_dir / "flights.csv", spec.digest(),
                          COLUMNS + SITL_COLUMNS if spec.sitl else COLUMNS)
    (out_dir / "campaign.json").write_text(json.dumps(
        {"digest": spec.digest(), **asdict(spec)}, indent=2))
    todo = [f for f in spec.flights() if f["flight_id"] not in results.done_ids]
    skipped = len(spec.flights()) - len(todo)
    if max_flights is not None:
        todo = todo[:max_flights]
    t0 = time.perf_counter()
    if not todo:
        return CampaignRun(results.path, 0, skipped, 0.0, 0)
    client, cluster = _client(scheduler, workers)
    try:
        # a worker may register after the connection (a loaded machine, a cluster starting):
        # wait for one rather than report 0 workers; none within the timeout is an error
        client.wait_for_workers(1, timeout=300)
        n_workers = len(client.scheduler_info()["workers"])
        futures = client.map(run_flight, todo, key=[f"flight-{spec.digest()}-{f['flight_id']}"
                                                    for f in todo], pure=False)
        bar = _Progress(len(todo), skipped, enabled=progress)
        with bar:
            for fut in as_completed(futures):
                row = fut.result()
                results.append(row)
                bar.advance(row)
        wall = time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return CampaignRun(results.path, len(todo), skipped, wall, n_workers)


class _Progress:
    """A rich progress bar (flights done, failures, rate); silent when disabled or not a tty."""

    def __init__(self, total: int, skipped: int, enabled: bool) -> None:
        self.enabled = enabled and os.environ.get("CI") != "true"
        self.total, self.skipped, self.failed = total, skipped, 0
        self._p = None

    def __enter__(self):
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._p = Progress(TextColumn("flights"), BarColumn(), MofNCompleteColumn(),
                               TextColumn("{task.fields[note]}"), TimeElapsedColumn(),
                               TimeRemainingColumn())
            self._p.__enter__()
            self._task = self._p.add_task("flights", total=self.total,
                                          note=f"({self.skipped} done before)")
        return self

    def advance(self, row) -> None:
        if not row.get("all_passed"):
            self.failed += 1
        if self._p is not None:
            self._p.update(self._task, advance=1,
                           note=f"({self.skipped} done before, {self.failed} failed checks)")

    def __exit__(self, *exc) -> None:
        if self._p is not None:
            self._p.__exit__(*exc)
