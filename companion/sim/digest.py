"""Digests of in-process `companion sim` runs: the guard that a speed change changed nothing.

``python -m companion.sim.digest [mission.yaml]`` prints one sha256 per variant of the run (the
mission as it is, the paper's AIFTSMC inner loop, the loop without the log, PX4's position
controller with a setpoint delay).  Each digest covers every cell of the per-tick log (all
columns, codes included) and the run's own summary (simulated time, physics steps, landed),
plus the plant's final state rows, as raw float64 bytes: equal digests mean bit-identical
runs.  ``tests/companion/test_sim_digest.py`` pins the aiftsmc one (see there why).
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

from companion.mission import load_mission
from companion.mission.schema import Mission
from companion.plant import fleet_for
from companion.report.log import COLUMN_NAMES

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"

# Log columns added after the pinned digests were recorded: constant in companion sim (tested
# where they are written), so left out to keep the pins comparable.
_NEWER_COLUMNS = ("state_lag_s",)
_DIGESTED = np.array([i for i, name in enumerate(COLUMN_NAMES) if name not in _NEWER_COLUMNS])


def variants(mission: Mission) -> dict[str, tuple[Mission, dict]]:
    """Name -> (mission, run_sim keyword arguments) of every digested variant."""
    ap = mission.autopilot
    aiftsmc = dataclasses.replace(mission, autopilot=dataclasses.replace(ap, inner_loop="aiftsmc"))
    px4_pos = dataclasses.replace(mission, control=dataclasses.replace(
        mission.control, law="px4_position"))
    return {
        "mission": (mission, {}),
        "inner_loop_aiftsmc": (aiftsmc, {}),
        "no_log": (mission, {"record": False}),
        "px4_position_delay": (px4_pos, {"setpoint_delay_s": 0.02}),
    }


def run_digest(mission: Mission, **kwargs) -> str:
    """sha256 of one `run_sim` (log cells, summary numbers, final plant rows)."""
    from companion.sim.runner import run_sim

    fleet = fleet_for(mission)
    run = run_sim(mission, fleet=fleet, **kwargs)
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(run.log.data[:, _DIGESTED], dtype=np.float64).tobytes())
    h.update(np.array([run.sim_time_s, run.physics_steps, float(run.all_landed),
                       run.control_rate_hz, run.physics_rate_hz], dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(fleet.states, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(fleet.estimates, dtype=np.float64).tobytes())
    return h.hexdigest()


def main(argv: list[str]) -> int:
    """``[mission.yaml] [--variant NAME]``."""
    only = None
    if "--variant" in argv:
        k = argv.index("--variant")
        only = argv[k + 1]
        argv = argv[:k] + argv[k + 2:]
    path = Path(argv[0]) if argv else FIELD160
    mission = load_mission(path)
    for name, (m, kw) in variants(mission).items():
        if only is not None and name != only:
            continue
        t0 = time.perf_counter()
        d = run_digest(m, **kw)
        print(f"{name:22s} {d}  ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
