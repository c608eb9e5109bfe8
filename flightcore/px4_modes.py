"""PX4 flight modes as they appear on the wire (HEARTBEAT / SET_MODE ``custom_mode``).

The companion decodes them from PX4's HEARTBEAT and requests them with DO_SET_MODE; the plant
encodes them in its HEARTBEAT and decodes the requests.  One table for both, built from
pymavlink's ``PX4_CUSTOM_*`` constants (PX4's ``px4_custom_mode.h``).  Main modes PX4 added
after the constants pymavlink carries are listed by value with the header's names, so that a
vehicle reporting one is named rather than shown as unknown.

``custom_mode = main_mode << 16 | sub_mode << 24`` (PX4's ``union px4_custom_mode`` read as a
little-endian uint32: bytes reserved, reserved, main, sub).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from pymavlink import mavutil

__all__ = ["Px4MainMode", "Px4AutoSubMode", "Px4Mode", "encode_custom_mode",
           "decode_custom_mode", "MODE_OFFBOARD", "MODE_HOLD", "MODE_LAND", "MODE_RTL"]


class Px4MainMode(IntEnum):
    """PX4 main mode (``PX4_CUSTOM_MAIN_MODE_*``)."""

    MANUAL = mavutil.PX4_CUSTOM_MAIN_MODE_MANUAL
    ALTCTL = mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL
    POSCTL = mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL
    AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
    ACRO = mavutil.PX4_CUSTOM_MAIN_MODE_ACRO
    OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
    STABILIZED = mavutil.PX4_CUSTOM_MAIN_MODE_STABILIZED
    RATTITUDE_LEGACY = mavutil.PX4_CUSTOM_MAIN_MODE_RATTITUDE
    # px4_custom_mode.h, newer than pymavlink's constants:
    SIMPLE = 9
    TERMINATION = 10
    ALTITUDE_CRUISE = 11


class Px4AutoSubMode(IntEnum):
    """PX4 sub mode of main mode AUTO (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY
    TAKEOFF = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF
    LOITER = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER
    MISSION = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION
    RTL = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL
    LAND = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND
    RTGS = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTGS
    FOLLOW_TARGET = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_FOLLOW_TARGET
    # px4_custom_mode.h, newer than pymavlink's constants:
    PRECLAND = 9
    VTOL_TAKEOFF = 10


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """``custom_mode`` word of a (main, sub) mode pair."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """Split a ``custom_mode`` word into its (main, sub) mode pair."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


@dataclass(frozen=True, slots=True)
class Px4Mode:
    """A PX4 flight mode as (main mode, sub mode)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of this mode."""
        return encode_custom_mode(self.main, self.sub)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        """Decode HEARTBEAT.custom_mode."""
        return cls(*decode_custom_mode(custom_mode))

    @property
    def name(self) -> str:
        """PX4-style name, e.g. ``OFFBOARD``, ``AUTO.LAND``, or ``UNKNOWN(main,sub)``."""
        try:
            main = Px4MainMode(self.main)
        except ValueError:
            return f"UNKNOWN({self.main},{self.sub})"
        if main is Px4MainMode.AUTO:
            try:
                return f"AUTO.{Px4AutoSubMode(self.sub).name}"
            except ValueError:
                return f"AUTO.UNKNOWN({self.sub})"
        return main.name

    def __str__(self) -> str:
        return self.name


MODE_OFFBOARD = Px4Mode(Px4MainMode.OFFBOARD, 0)
MODE_HOLD = Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
MODE_LAND = Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.LAND)
MODE_RTL = Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.RTL)
