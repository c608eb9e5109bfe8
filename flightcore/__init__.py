"""flightcore: what the companion and the sim_bridge plant share, and nothing else.

Both sides import this package; it imports neither of them (``tests/test_package_layout.py``).
It holds the frame conventions (``frames``: ENU/NED, FLU/FRD, quaternions, geodetic), the
error base classes both raise (``errors``), the F450 airframe parameters (``vehicle``), PX4's
flight-mode encoding (``px4_modes``), the sliding-mode scalar primitives of the AIFTSMC laws
(``sliding``, compiled and inlined into kernels on both sides) and the numba kernel-cache
set-up (``kernel_cache``), which runs on import, before any kernel is defined.
"""

from flightcore import kernel_cache

#: where this source version's compiled kernels are cached (see flightcore.kernel_cache)
KERNEL_CACHE_DIR = kernel_cache.configure()
