"""The "field160 with each law" table of docs/campaign.md, from runs.

    python -m tools.law_table          # four companion sim flights, ~1-4 min

Flies ``missions/field160.yaml`` in-process (``companion sim``, ideal estimate) once per
``control.law`` and prints each law's checks, worst follower formation RMS (eq. 11 recomputed
from the log), leader tracking RMS, minimum separation and coverage.  Nothing is typed in.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from companion.mission import load_mission
from companion.report import check_requirements, compute_metrics, mission_info_from_mission

ROOT = Path(__file__).resolve().parents[1]
LAWS = ("aiftsmc", "linear_smc", "pid", "px4_position")


def _row(law: str) -> str:
    from companion.sim.runner import run_sim

    base = load_mission(ROOT / "missions" / "field160.yaml")
    m = dataclasses.replace(base, control=dataclasses.replace(base.control, law=law))
    run = run_sim(m)
    metrics = compute_metrics(run.log.to_arrays(), mission_info_from_mission(m))
    checks = check_requirements(metrics)
    failed = [c for c in checks if not c.passed]
    verdict = f"{len(checks) - len(failed)}/{len(checks)}"
    if failed:
        verdict += " (" + ", ".join(f"{c.name} {c.value:.3g} {c.unit}" for c in failed) + ")"
    form = max(s.rms_m for vid in metrics.follower_ids for s in metrics.formation[vid].values())
    return (f"| {law} | {verdict} | {form:.3f} m | {metrics.leader_tracking_rms_m:.3f} m | "
            f"{metrics.min_separation_m:.2f} m | {100 * metrics.coverage_fraction:.2f} % |")


def main() -> int:
    """Fly field160 once per law and print the table."""
    print("| law | checks | formation RMS (worst axis) | leader RMS | min separation | coverage |")
    print("|---|---|---|---|---|---|")
    for law in LAWS:
        print(_row(law), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
