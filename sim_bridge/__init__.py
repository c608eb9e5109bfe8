"""PX4-like SITL MAVLink plant: N emulated PX4 vehicles on the F450 dynamics.

``SimBridge(BridgeConfig(...))`` is the library entry point; ``python -m sim_bridge`` the CLI.
Names are imported lazily so that ``import sim_bridge.dynamics`` stays light.
"""

import flightcore  # noqa: F401 - sets the numba cache directory before any kernel is defined

_LAZY = {"SimBridge": "sim_bridge.bridge", "BridgeConfig": "sim_bridge.config",
         "free_udp_port_block": "sim_bridge.config"}

__all__ = list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sim_bridge' has no attribute {name!r}")
