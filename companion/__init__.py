"""companion: APF guidance + AIFTSMC formation control of PX4 quadrotors over MAVLink."""

# Importing flightcore points numba's cache at this source version's directory before any
# kernel of the companion is defined (flightcore.kernel_cache).
from flightcore import KERNEL_CACHE_DIR

__all__ = ["KERNEL_CACHE_DIR"]
