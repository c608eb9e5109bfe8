"""`flightcore.jit.kernel` really compiles without numba's reference counting (issue 9)."""

from __future__ import annotations

import numpy as np
from numba import njit

from flightcore.jit import kernel


def _row_sum(a, i):
    r = a[i]                      # a view: two atomic reference-count updates with NRT on
    s = 0.0
    for j in range(r.shape[0]):
        if r[j] > 0.0:
            s += r[j]
    return s


def _refcount_calls(dispatcher) -> int:
    ir = next(iter(dispatcher.inspect_llvm().values()))
    return ir.count("@NRT_incref") + ir.count("@NRT_decref")


def test_that_a_kernel_has_no_reference_counting_where_njit_has_it():
    a = np.array([[1.0, -2.0, 3.0], [4.0, 5.0, -6.0]])
    with_nrt = njit(_row_sum)
    without = kernel(cache=False)(_row_sum)
    assert with_nrt(a, 1) == without(a, 1) == 9.0
    assert _refcount_calls(with_nrt) > 0
    assert _refcount_calls(without) == 0


def test_that_the_sim_loop_and_its_hot_kernels_are_compiled_without_it():
    from companion.formation.position_law import agent_law_kernel
    from companion.pilot import _pilot_tick_kernel
    from companion.recording import _record_kernel
    from companion.sim.tick_loop import run_ticks
    from sim_bridge.dynamics.quadrotor import _fleet_kernel, _fleet_kernel_px4, fleet_step

    for d in (run_ticks, _pilot_tick_kernel, agent_law_kernel, _record_kernel, fleet_step,
              _fleet_kernel, _fleet_kernel_px4):
        assert d.targetoptions.get("_nrt") is False, d.py_func.__qualname__
