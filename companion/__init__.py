"""companion: APF guidance + AIFTSMC formation control of PX4 quadrotors over MAVLink."""

from companion import _kernel_cache

#: where this version's compiled kernels are cached (see companion._kernel_cache)
KERNEL_CACHE_DIR = _kernel_cache.configure()
