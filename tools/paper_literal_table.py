"""The "defaults against the paper as printed" table of docs/paper-notes.md, from runs.

    python -m tools.paper_literal_table          # three in-process flights, ~1-3 min

Flies ``companion sim`` (in-process, 100 Hz control, 1 kHz physics) on
``missions/field160.yaml`` with its default inner loop (px4), on the same file with
``--inner-loop aiftsmc`` (the paper's attitude law with this build's smooth, bounded laws) and
on ``missions/examples/field160_paper_literal.yaml`` (literal sig/sign, ever-increasing
adaptive laws, lambda 1.2, attitude AIFTSMC), computes the metrics from each log and prints the
markdown table.  Nothing is typed in.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from companion.mission import load_mission
from companion.report import check_requirements, compute_metrics, mission_info_from_mission

ROOT = Path(__file__).resolve().parents[1]
FOLLOWER = "uav3"


def _flight(mission) -> dict[str, str]:
    from companion.sim.runner import run_sim

    run = run_sim(mission)
    info = mission_info_from_mission(mission)
    arrays = run.log.to_arrays()
    m = compute_metrics(arrays, info)
    checks = check_requirements(m)
    worst = max(((s.rms_m, f"{vid}.{ax}") for vid in m.follower_ids
                 for ax, s in m.formation[vid].items()), default=(math.nan, "-"))
    sat = max(m.thrust_saturation_time_s.items(), key=lambda kv: kv[1])
    chat = m.chattering_per_s[FOLLOWER]
    rows = arrays["vehicle"] == FOLLOWER
    flown = rows & np.isin(arrays["phase"], ("takeoff", "coverage", "landing"))
    last = np.flatnonzero(flown)[-1]
    return {
        "checks passed": f"{sum(c.passed for c in checks)}/{len(checks)}",
        "leader tracking RMS": f"{m.leader_tracking_rms_m:.3f} m",
        "worst follower formation RMS (axis)": f"{worst[0]:.3f} m ({worst[1]})",
        "thrust-saturation time (worst vehicle)": f"{sat[1]:.1f} s ({sat[0]})",
        f"chattering, yaw torque command of {FOLLOWER} (total variation per s)":
            f"{chat.get('torque_cmd_z_n_m', math.nan):.3g} N m/s",
        f"chattering, roll torque command of {FOLLOWER}":
            f"{chat.get('torque_cmd_x_n_m', math.nan):.3g} N m/s",
        f"adaptive gains at the last flown tick, {FOLLOWER} x (k1, k2)":
            f"({arrays['k1_x'][last]:.2f}, {arrays['k2_x'][last]:.2f})",
    }


def main() -> int:
    """Fly the three columns' flights and print the table."""
    base = load_mission(ROOT / "missions" / "field160.yaml")
    aiftsmc = dataclasses.replace(base, autopilot=dataclasses.replace(base.autopilot,
                                                                      inner_loop="aiftsmc"))
    literal = load_mission(ROOT / "missions" / "examples" / "field160_paper_literal.yaml")
    columns = {
        "field160 (px4 inner loop)": _flight(base),
        "field160 `--inner-loop aiftsmc`": _flight(aiftsmc),
        "field160_paper_literal (aiftsmc)": _flight(literal),
    }
    names = list(columns)
    print("| | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for key in next(iter(columns.values())):
        print(f"| {key} | " + " | ".join(columns[n][key] for n in names) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
