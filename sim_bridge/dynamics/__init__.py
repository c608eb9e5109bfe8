"""Eq. (1) quadrotor plant, rotor mixing, wind models; see docs/notes/dynamics.md.

``Fleet`` and friends are imported lazily (PEP 562) because the inner loop in
``sim_bridge.autopilot`` imports ``params`` from here while ``quadrotor`` imports the inner loop.
"""

from flightcore.vehicle import QuadrotorParams
from sim_bridge.dynamics.state import (
    EUL,
    EUL_RATE,
    MOTOR,
    POS,
    STATE_WIDTH,
    VEL,
    VehicleState,
    pack,
    unpack,
)
from sim_bridge.dynamics.wind import WindModel, wind_from_config

_LAZY = ("Fleet", "SetpointMode", "ATTITUDE", "RATES", "DISARMED", "bench_fleet")

__all__ = ["QuadrotorParams", "VehicleState", "pack", "unpack", "POS", "VEL", "EUL", "EUL_RATE",
           "MOTOR", "STATE_WIDTH", "WindModel", "wind_from_config", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        from sim_bridge.dynamics import quadrotor
        return getattr(quadrotor, name)
    raise AttributeError(f"module 'sim_bridge.dynamics' has no attribute {name!r}")
