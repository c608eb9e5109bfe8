"""The companion's compiled (numba) kernels: loaded or compiled before anything is armed.

On a fresh machine nothing is cached and the first call of each kernel compiles it (10-30 s
on a busy 2-core machine).  Mid-flight that would starve the vehicles of setpoints, so
``companion fly`` runs one throw-away controller tick through every path the flight uses
before it starts a plant or talks to a vehicle, and says so when it has to compile.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

#: One-time compile on an idle 2-core machine (measured 13-14 s; 2-3x that while another
#: CPU-heavy job runs).
FIRST_COMPILE_ESTIMATE_S = 15


#: Written into the cache directory of this source version after a complete warm-up.
WARM_MARKER = "flight-kernels-warm"


def cache_is_warm() -> bool:
    """Tell whether the flight kernels of this source version were compiled and cached.

    True once a warm-up completed with this cache directory (it is keyed by the sources, so
    an edit starts cold).  A scan of numba's index files cannot say it: a process may import
    modules whose other kernels the flight never compiles.
    """
    return (Path(cache_dir()) / WARM_MARKER).exists()


def is_cached(dispatcher) -> bool:
    """Tell whether a numba kernel has an on-disk cache index (its first call loads it).

    False: the first call compiles it.
    """
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return index is not None and Path(index).exists()


def cache_dir() -> str:
    """Where numba keeps the compiled kernels of this source version (flightcore.kernel_cache)."""
    import numba

    # numba.config sets its options at import time, from the environment: no static attribute
    return str(numba.config.CACHE_DIR)  # type: ignore[attr-defined]


def warm_up_flight_kernels(mission, plan, *, file=None) -> float:
    """Run one throw-away tick of every compiled path of the flight; return the wall seconds.

    The paths are the pilot's object and row paths and the tick recorder.  Prints a line first
    when the kernels must be compiled.
    """
    from companion.formation.agent import AgentState
    from companion.pilot import FormationPilot
    from companion.recording import TickRecorder

    out = sys.stderr if file is None else file
    cold = not cache_is_warm()
    if cold:
        print(f"compiling flight kernels, first run only, ~{FIRST_COMPILE_ESTIMATE_S} s or more "
              f"(cache: {cache_dir()})", file=out, flush=True)
    t0 = time.perf_counter()
    pilot = FormationPilot(mission, plan)
    states = {v.id: AgentState(0.0, list(v.start_enu_m), [0.0] * 3, [0.0] * 3)
              for v in mission.vehicles}
    pilot.reset(0.0, states)
    pilot.step(0.01, states)
    rows = np.array([[*v.start_enu_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] for v in mission.vehicles])
    cmd = pilot.step_rows(0.02, rows)             # the compiled path the flight uses
    ids = tuple(v.id for v in mission.vehicles)
    TickRecorder(ids, pilot.leader_id, [], 1.0, capacity_ticks=4).record_rows(
        0.02, plan.phase(0.02), False, rows, cmd)
    from companion.obstacle import nearest_surface_distance_m

    nearest_surface_distance_m(rows[:, :3], mission.obstacles)   # the report's clearance
    from companion.guidance.coverage import _mark_capsules

    # the report's coverage metric: compiled here, not after the flight
    _mark_capsules(np.zeros((1, 2)), 1.0, 0.0, 0.0, 1.0, np.zeros((1, 1), dtype=np.bool_))
    from companion.spray import _gate_kernel

    z = np.zeros((len(ids), 2))
    _gate_kernel(z, z, z, 0.0, 0.0, z, np.zeros((3, 2)), np.array([0, 3], dtype=np.int64),
                 0.0, 1.0, np.zeros(len(ids), dtype=np.bool_))
    from companion.velocity_blend import VelocityBlend

    blend = VelocityBlend(len(ids), 1.0)
    blend.update(0.0, rows[:, 0:3], rows[:, 3:6])
    blend.update(np.full(len(ids), 0.01), rows[:, 0:3], rows[:, 3:6])
    took = time.perf_counter() - t0
    marker = Path(cache_dir()) / WARM_MARKER
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.touch()
    if cold:
        print(f"flight kernels compiled in {took:.0f} s", file=out, flush=True)
    return took
