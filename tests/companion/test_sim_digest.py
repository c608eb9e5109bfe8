"""`companion sim` is bit-identical to the build the speed work started from (issue 9).

The digest (`companion.sim.digest`) covers every cell of the field160 per-tick log, the run's
summary and the plant's final rows.  It was recorded before the per-tick Python overhead of
`run_sim` was removed (commit c01218c, field160 with the paper's AIFTSMC inner loop, the
per-tick log and the velocity blend on) and is unchanged after it.

Only the ``aiftsmc`` variant is pinned: the ``px4`` inner-loop plant (fastmath kernels)
compiles to different machine code depending on whether its callee kernels were compiled in
the same process or loaded from numba's cache, and its floats differ with that (measured:
two digests for one source, one per compile history), so a pinned ``px4`` digest would
depend on test order.  `python -m companion.sim.digest` prints all four variants for
checking by hand in a fresh and in a cached process.
"""

from __future__ import annotations

from companion.mission import load_mission
from companion.sim.digest import FIELD160, run_digest, variants

RECORDED_AIFTSMC = "81b8d2fd2daafc956bc583cef0114e079e4f1907b48e3e247b2c1953f82473c8"


def test_that_the_field160_aiftsmc_sim_is_bit_identical_to_the_recorded_run():
    mission, kwargs = variants(load_mission(FIELD160))["inner_loop_aiftsmc"]
    assert run_digest(mission, **kwargs) == RECORDED_AIFTSMC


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
