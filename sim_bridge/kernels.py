"""The plant's compiled (numba) kernels: loaded or compiled before any socket is bound.

A kernel compiled on its first call would stop a running plant for 10-30 s on a fresh machine
(nothing cached yet): the vehicles' time stands still while their clients' does not.  So the
bridge runs every kernel once on a scratch fleet before it opens its ports.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from numba.core.registry import CPUDispatcher

#: One-time compile on an idle 2-core machine (measured 13-14 s; 2-3x that while another
#: CPU-heavy job runs).
FIRST_COMPILE_ESTIMATE_S = 15


def _dispatchers(prefix: str):
    for name, mod in list(sys.modules.items()):
        if name == prefix or name.startswith(prefix + "."):
            yield from (f for f in vars(mod).values() if isinstance(f, CPUDispatcher))


def cache_is_warm(prefix: str = "sim_bridge") -> bool:
    """Tell whether every cached kernel of the imported ``prefix`` modules is on disk.

    True: each has an on-disk index, so loading is quick.  False: the first call compiles.
    """
    import sim_bridge.dynamics.quadrotor  # noqa: F401 - imports every plant kernel

    for f in _dispatchers(prefix):
        cache = getattr(f, "_cache", None)
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
        if index is not None and not os.path.exists(index):
            return False
    return True


def cache_dir() -> str:
    """Where numba keeps the compiled kernels of this source version (flightcore.kernel_cache)."""
    import numba

    return str(numba.config.CACHE_DIR)  # type: ignore[attr-defined]  # set at run time


def warm_up_fleet(fleet) -> float:
    """Run every plant kernel once on a one-vehicle copy of ``fleet``; return the wall seconds.

    The copy has the same airframe, wind, inner loop and rate, hence the same compiled
    specialisations.
    """
    from sim_bridge.dynamics.quadrotor import ATTITUDE, DISARMED, RATES, Fleet

    t0 = time.perf_counter()
    scratch = Fleet(fleet.params, fleet.wind, np.zeros((1, 3)), np.zeros(1),
                    fleet.inner_loop, fleet.physics_rate_hz)
    hover_n = fleet.params.mass_kg * fleet.params.gravity_m_s2
    for mode in (ATTITUDE, RATES, DISARMED):
        scratch.set_setpoint(0, hover_n, np.zeros(3), mode)
        scratch.step(2)
    scratch.accel_enu_m_s2(0)
    scratch.wind_force_torque(0.0)
    return time.perf_counter() - t0
