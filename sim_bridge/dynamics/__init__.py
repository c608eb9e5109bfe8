"""Eq. (1) quadrotor plant, rotor mixing, wind models; see docs/contracts.md."""

from sim_bridge.dynamics.params import QuadrotorParams
from sim_bridge.dynamics.quadrotor import (ATTITUDE, DISARMED, RATES, Fleet, SetpointMode,
                                           bench_fleet)
from sim_bridge.dynamics.state import (EUL, EUL_RATE, MOTOR, POS, STATE_WIDTH, VEL,
                                       VehicleState, pack, unpack)
from sim_bridge.dynamics.wind import WindModel, wind_from_config

__all__ = ["QuadrotorParams", "Fleet", "SetpointMode", "ATTITUDE", "RATES", "DISARMED",
           "bench_fleet", "VehicleState", "pack", "unpack", "POS", "VEL", "EUL", "EUL_RATE",
           "MOTOR", "STATE_WIDTH", "WindModel", "wind_from_config"]
