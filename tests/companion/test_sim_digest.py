"""`companion sim` is bit-identical to recorded runs (issue 9's speed work must not change floats).

The digest (`companion.sim.digest`) covers every cell of the field160 per-tick log, the run's
summary and the plant's final rows.  It was recorded before the per-tick Python overhead of
`run_sim` was removed (commit c01218c, field160 with the paper's AIFTSMC inner loop, the
per-tick log and the velocity blend on) and is unchanged after it.

The plant's kernels are compiled with fastmath (contract, reassoc): their machine code, and
so their floats, depend on the compile history -- whether a callee kernel was compiled in the
same process, standalone or inside its caller, or loaded from numba's cache (measured: the
same source gives one digest compiled fresh, another loaded from a cache that process wrote,
a third from a cache the test suite wrote).  So the run is digested in a child process with
an empty private numba cache, where the history is always the same: every kernel compiled
fresh, in the digest module's order.  `python -m companion.sim.digest` prints all four
variants for checking by hand.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from companion.mission import load_mission
from companion.sim.digest import FIELD160, run_digest, variants

ROOT = Path(__file__).resolve().parents[2]
# recorded at 8c174d1 (before the speed work), fresh numba cache; "mission" (the px4 inner
# loop) re-recorded when the px4 plant moved to a quaternion RK4 (same plant to 4e-10 m over an
# 8 s flight; tests/sim_bridge/test_dynamics.py checks its derivative against NumPy)
RECORDED = {
    "mission": "54a07ef7034fcfc5c2a9815aa6acfe1f4f8299847a02808373c7f47c61f04b64",
    "inner_loop_aiftsmc": "81b8d2fd2daafc956bc583cef0114e079e4f1907b48e3e247b2c1953f82473c8",
}
RECORDED_AIFTSMC = RECORDED["inner_loop_aiftsmc"]


def test_that_the_field160_sims_are_bit_identical_to_the_recorded_runs(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-m", "companion.sim.digest"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900, check=True).stdout
    got = {line.split()[0]: line.split()[1] for line in out.splitlines()}
    assert {k: got[k] for k in RECORDED} == RECORDED


def test_that_the_digest_sees_a_one_ulp_change(monkeypatch):
    """The digest is not blind: a start 1 ulp away changes it."""
    import numpy as np

    from companion.sim import digest

    mission, kwargs = variants(load_mission(FIELD160))["inner_loop_aiftsmc"]
    real = digest.fleet_for

    def nudged(m):
        fleet = real(m)
        s = fleet._states
        s[0, 0] = np.nextafter(s[0, 0], np.inf)     # start 1 ulp further East
        return fleet

    monkeypatch.setattr(digest, "fleet_for", nudged)
    assert run_digest(mission, **kwargs) != RECORDED_AIFTSMC
