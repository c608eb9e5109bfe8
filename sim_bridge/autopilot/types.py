"""Small value types shared by the autopilot modules."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class MavResult(enum.IntEnum):
    """``MAV_RESULT``."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class Severity(enum.IntEnum):
    """``MAV_SEVERITY``."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class LandedState(enum.IntEnum):
    """``MAV_LANDED_STATE``."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class PlantMode(enum.Enum):
    """What the plant's inner loop is asked to track."""

    ATTITUDE = "attitude"   # vec = Euler (roll, pitch, yaw) [rad; body FLU in ENU]
    RATES = "rates"         # vec = body rates [rad/s; FLU]
    DISARMED = "disarmed"   # motors commanded to zero


@dataclass(frozen=True, slots=True)
class PlantCommand:
    """Setpoint handed to ``Fleet.set_setpoint`` (held until replaced)."""

    mode: PlantMode
    thrust_n: float
    vec: tuple[float, float, float]


PLANT_DISARMED = PlantCommand(PlantMode.DISARMED, 0.0, (0.0, 0.0, 0.0))


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    """A SET_ATTITUDE_TARGET that passed validation, already converted for the plant.

    ``q_frd2ned_wxyz`` / ``thrust_norm`` / ``body_rates_frd_rad_s`` are kept as received for
    the ATTITUDE_TARGET echo; ``euler_enu_rad`` / ``body_rates_flu_rad_s`` / ``thrust_n`` are
    what the plant gets.
    """

    t_s: float
    attitude: bool                 # attitude branch active (proof-of-life "attitude")
    body_rates: bool               # rates branch active (proof-of-life "body_rate")
    q_frd2ned_wxyz: tuple[float, float, float, float] | None
    euler_enu_rad: tuple[float, float, float] | None
    body_rates_frd_rad_s: tuple[float, float, float]
    body_rates_flu_rad_s: tuple[float, float, float]
    thrust_norm: float
    thrust_n: float
    stamp_ms: int = 0              # the sender's time_boot_ms (lockstep: the period it answers)


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """A SET_POSITION_TARGET_LOCAL_NED that PX4 would publish, converted to the plant's ENU.

    NaN components are the ones the ``type_mask`` ignores (PX4's "not controlled").
    ``position`` / ``velocity`` / ``acceleration`` are the ``offboard_control_mode`` flags the
    message feeds (any finite component); ``in_offboard``: it arrived while the vehicle was in
    Offboard, so PX4 published it as its trajectory setpoint (before that it is only proof of
    life).  Positions are in the plant's world ENU (the vehicle's local origin added).
    """

    t_s: float
    pos_enu_m: tuple[float, float, float]
    vel_enu_m_s: tuple[float, float, float]
    acc_enu_m_s2: tuple[float, float, float]
    yaw_enu_rad: float             # NaN: hold the current yaw
    yaw_rate_enu_rad_s: float      # NaN: none (z-up: counter-clockwise positive)
    position: bool
    velocity: bool
    acceleration: bool
    in_offboard: bool
    stamp_ms: int = 0              # the sender's time_boot_ms (lockstep: the period it answers)
    attitude = False               # never the attitude / rates branch (Commander reads these)
    body_rates = False


@dataclass(slots=True)
class VehicleKinematics:
    """Per-tick view of one plant row, in the core's frames (ENU / FLU)."""

    t_s: float
    pos_enu_m: np.ndarray          # (3,) world ENU (shared by all vehicles)
    vel_enu_m_s: np.ndarray        # (3,)
    euler_rad: np.ndarray          # (3,) roll, pitch, yaw; FLU in ENU
    euler_rate_rad_s: np.ndarray   # (3,)
