"""Terminal output: run progress (sim time, wall time, speed factor) and the metrics table.

Uses rich when the output is a terminal; plain, line-oriented text otherwise (CI logs, pipes).
"""

from __future__ import annotations

import math
import sys
import time
from typing import IO, TYPE_CHECKING, Sequence

from companion.report.metrics import Check, Metrics

if TYPE_CHECKING:                 # rich is imported only when a console is drawn
    from rich.console import JustifyMethod
    from rich.progress import Progress, TaskID


def _is_tty(file: IO[str]) -> bool:
    try:
        return bool(file.isatty())
    except (AttributeError, ValueError):
        return False


class SimProgress:
    """Progress display for a simulation run.

    ``update(sim_t_s)`` is cheap (one ``perf_counter`` call; rendering is rate-limited), so
    it may be called every control tick::

        with SimProgress(total_sim_s=120.0, label="field160") as prog:
            while ...:
                prog.update(sim_t_s)

    Parameters
    ----------
    total_sim_s
        Expected simulated duration [s] (for the bar; the run may end earlier or later).
    label
        Text in front of the bar.
    file
        Output stream (default ``sys.stderr``).  Not a TTY -> plain lines every
        ``plain_interval_s`` wall seconds plus a final line.
    force_plain
        Plain text even on a terminal.

    The wall time shown counts from ``__enter__``; the speed factor counts simulated and wall
    time from the first ``update``, as the final line of ``companion sim`` does.
    """

    def __init__(self, total_sim_s: float, *, label: str = "sim", file: IO[str] | None = None,
                 plain_interval_s: float = 5.0, force_plain: bool = False) -> None:
        self.total_sim_s = float(total_sim_s)
        self.label = label
        self.file = file if file is not None else sys.stderr
        self.plain = force_plain or not _is_tty(self.file)
        self.plain_interval_s = plain_interval_s
        self.sim_t_s = 0.0
        self._t0_sim: float | None = None
        self._wall0 = 0.0
        # wall clock at the first update: the speed counts from there, so the time before
        # the loop's first tick (compiling its kernels on a cold cache) does not dilute it
        self._wall_first: float | None = None
        self._next_render = 0.0
        self._progress: Progress | None = None
        self._task: TaskID | None = None

    # -- context ---------------------------------------------------------------------------
    def __enter__(self) -> "SimProgress":
        self._wall0 = time.perf_counter()
        self._next_render = self._wall0
        if not self.plain:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn

            progress = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(),
                TextColumn("sim {task.fields[sim]}  wall {task.fields[wall]}  "
                           "[cyan]x{task.fields[speed]}"),
                console=Console(file=self.file), transient=False)
            self._progress = progress
            progress.start()
            self._task = progress.add_task(self.label, total=self.total_sim_s or None,
                                                 sim="0.0 s", wall="0.0 s", speed="-")
        return self

    def __exit__(self, *exc) -> None:
        self._render(final=True)
        if self._progress is not None:
            self._progress.stop()

    # -- numbers ---------------------------------------------------------------------------
    @property
    def wall_s(self) -> float:
        """Wall time since ``__enter__`` [s]."""
        return time.perf_counter() - self._wall0

    @property
    def speed_factor(self) -> float:
        """Simulated seconds per wall second, both counted from the first update."""
        if self._wall_first is None:
            return math.nan
        w = time.perf_counter() - self._wall_first
        sim = self.sim_t_s - (self._t0_sim or 0.0)
        return sim / w if w > 0 else math.nan

    def update(self, sim_t_s: float) -> None:
        """Report the current simulation time [s]."""
        now = time.perf_counter()
        if self._t0_sim is None:
            self._t0_sim = float(sim_t_s)
            self._wall_first = now
        self.sim_t_s = float(sim_t_s)
        if now >= self._next_render:
            self._next_render = now + (self.plain_interval_s if self.plain else 0.1)
            self._render()

    def _render(self, final: bool = False) -> None:
        sim = self.sim_t_s - (self._t0_sim or 0.0)
        sp = self.speed_factor
        speed = f"{sp:.1f}" if math.isfinite(sp) else "-"
        if self._progress is not None and self._task is not None:
            self._progress.update(self._task, completed=sim, sim=f"{sim:.1f} s",
                                  wall=f"{self.wall_s:.1f} s", speed=speed)
        elif final or sim > 0:
            tot = f"/{self.total_sim_s:.1f}" if self.total_sim_s else ""
            tag = "done" if final else "..."
            print(f"{self.label}: sim {sim:.1f}{tot} s  wall {self.wall_s:.1f} s  "
                  f"x{speed} real time {tag}", file=self.file, flush=True)


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.3e}"
    return f"{v:.4g}"


def summary_lines(metrics: Metrics) -> list[tuple[str, str]]:
    """(name, value) pairs of the informational metrics shown under the checks."""
    m = metrics
    sat = max(m.thrust_saturation_time_s.values(), default=math.nan)
    chat = {vid: ch.get("thrust_cmd_n", math.nan) for vid, ch in m.chattering_per_s.items()}
    return [
        ("mission time",
         f"{m.mission_time_s:.1f} s" + ("" if m.mission_completed else " (not landed)")),
        ("take-off complete (all > 0.5 m)", f"{m.t_airborne_s:.2f} s"),
        ("coverage", f"{100 * m.coverage_fraction:.2f} % ({m.coverage_method})"),
        ("leader tracking RMS / max", f"{_fmt(m.leader_tracking_rms_m)} / "
                                      f"{_fmt(m.leader_tracking_max_m)} m"),
        ("min separation", f"{_fmt(m.min_separation_m)} m {'-'.join(m.min_separation_pair)} "
                           f"at {m.min_separation_t_s:.1f} s"),
        ("max thrust-saturation time", f"{_fmt(sat)} s"),
        ("tilt (flown peak judged; command clamp "
         f"{_fmt(math.degrees(m.tilt_clamp_rad))} deg)",
         ", ".join(f"{k} flown {_fmt(math.degrees(v))} / commanded "
                   f"{_fmt(math.degrees(m.max_tilt_cmd_rad.get(k, math.nan)))} deg, at clamp "
                   f"{_fmt(m.tilt_clamp_time_s.get(k, math.nan))} s"
                   for k, v in m.max_tilt_rad.items())),
        ("thrust chattering (TV/s)", ", ".join(f"{k} {_fmt(v)} N/s" for k, v in chat.items())),
        ("spraying (boom on)", ", ".join(
            f"{k} {v:.1f} s over {m.sprayed_length_m.get(k, 0.0):.1f} m, switched on "
            f"{m.spray_switches.get(k, 0)} times" for k, v in m.spray_on_time_s.items())),
    ]


def print_metrics_table(metrics: Metrics, checks: Sequence[Check], *,
                        file: IO[str] | None = None, force_plain: bool = False) -> bool:
    """Print the requirement checks and key metrics; return True iff every check passed."""
    out = file if file is not None else sys.stdout
    ok = all(c.passed for c in checks)
    rows = [(c.name, f"{_fmt(c.value)} {c.unit}".strip(), f"{c.op} {_fmt(c.limit)}",
             "PASS" if c.passed else "FAIL") for c in checks]
    if force_plain or not _is_tty(out):
        w = max((len(r[0]) for r in rows), default=10)
        print(f"{'check':<{w}}  {'value':>14}  {'limit':>12}  result", file=out)
        for name, val, lim, res in rows:
            print(f"{name:<{w}}  {val:>14}  {lim:>12}  {res}", file=out)
        for name, val in summary_lines(metrics):
            print(f"{name}: {val}", file=out)
        print(f"requirements: {'ALL PASSED' if ok else 'FAILED'} "
              f"({sum(c.passed for c in checks)}/{len(checks)})", file=out)
        return ok
    from rich.console import Console
    from rich.table import Table

    con = Console(file=out)
    t = Table(title="Requirements (computed from the log)")
    justify: tuple[tuple[str, JustifyMethod], ...] = (
        ("check", "left"), ("value", "right"), ("limit", "right"), ("", "center"))
    for col, just in justify:
        t.add_column(col, justify=just)
    for name, val, lim, res in rows:
        t.add_row(name, val, lim, f"[green]{res}" if res == "PASS" else f"[bold red]{res}")
    con.print(t)
    s = Table(show_header=False, box=None)
    for name, val in summary_lines(metrics):
        s.add_row(f"[dim]{name}", val)
    con.print(s)
    con.print(f"[bold {'green' if ok else 'red'}]requirements: "
              f"{'ALL PASSED' if ok else 'FAILED'} ({sum(c.passed for c in checks)}/{len(checks)})")
    return ok
