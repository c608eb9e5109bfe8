"""PX4 flight modes as they appear on the wire (HEARTBEAT custom_mode / base_mode).

Sources: PX4 ``px4_custom_mode.h`` (``custom_mode = main_mode << 16 | sub_mode << 24``,
the table in :mod:`flightcore.px4_modes`),
``streams/HEARTBEAT.hpp`` (base_mode flags) and the SITL captures in
``docs/notes/sim_bridge.md`` (disarmed Hold 0x1d, armed 0x9d, Offboard 0x01 / 0x11 / 0x91).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from flightcore.px4_modes import Px4AutoSubMode, Px4MainMode, decode_custom_mode, encode_custom_mode

#: PX4 main modes and AUTO sub modes: the table the companion decodes with too.
MainMode = Px4MainMode
AutoSubMode = Px4AutoSubMode


class BaseModeFlag(enum.IntFlag):
    """``MAV_MODE_FLAG``."""

    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


class MavState(enum.IntEnum):
    """``MAV_STATE`` (HEARTBEAT.system_status)."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7
    FLIGHT_TERMINATION = 8


class NavState(enum.Enum):
    """Navigation states the emulated commander can be in.

    ``needs_manual`` modes can be selected while disarmed (PX4 always allows a mode change
    while disarmed) but never armed or entered in flight: the plant has no RC / manual
    control input, exactly like an offboard-only SITL set-up.
    """

    MANUAL = (MainMode.MANUAL, 0)
    ALTCTL = (MainMode.ALTCTL, 0)
    POSCTL = (MainMode.POSCTL, 0)
    ACRO = (MainMode.ACRO, 0)
    STABILIZED = (MainMode.STABILIZED, 0)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    HOLD = (MainMode.AUTO, AutoSubMode.LOITER)
    TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    LAND = (MainMode.AUTO, AutoSubMode.LAND)
    RTL = (MainMode.AUTO, AutoSubMode.RTL)

    @property
    def custom_mode(self) -> int:
        """PX4 ``custom_mode`` word: main mode in byte 2, sub mode in byte 3."""
        return encode_custom_mode(*self.value)

    @property
    def is_auto(self) -> bool:
        """Whether this is an auto mode (PX4 main mode AUTO: Hold, Takeoff, Land, Return...)."""
        return self.value[0] == MainMode.AUTO

    @property
    def needs_manual(self) -> bool:
        """Whether this mode needs manual control input (an RC or joystick)."""
        return self in _MANUAL_MODES


_MANUAL_MODES = frozenset({NavState.MANUAL, NavState.ALTCTL, NavState.POSCTL, NavState.ACRO,
                           NavState.STABILIZED})


class ModeLookupError(ValueError):
    """A (main, sub) pair that PX4 does not know or this plant does not implement."""


def nav_state_from_px4_mode(main_mode: int, sub_mode: int) -> NavState:
    """NavState of a DO_SET_MODE / SET_MODE (main, sub) pair, as Commander decodes it.

    Raises ``ModeLookupError`` for AUTO.MISSION (no mission support: PX4 rejects it without a
    valid mission) and for everything PX4 rejects ("Unsupported auto mode").
    """
    if main_mode == MainMode.AUTO:
        table = {AutoSubMode.LOITER: NavState.HOLD, AutoSubMode.TAKEOFF: NavState.TAKEOFF,
                 AutoSubMode.LAND: NavState.LAND, AutoSubMode.RTL: NavState.RTL}
        try:
            return table[AutoSubMode(sub_mode)]
        except (ValueError, KeyError):
            raise ModeLookupError(f"unsupported auto sub mode {sub_mode}") from None
    for nav in NavState:
        if nav.value[0] == main_mode and not nav.is_auto:
            # POSCTL sub modes (orbit, slow) collapse onto POSCTL.
            return nav
    raise ModeLookupError(f"unknown main mode {main_mode}")


def nav_state_from_custom_mode(custom_mode: int) -> NavState:
    """NavState of a ``custom_mode`` word (SET_MODE message)."""
    return nav_state_from_px4_mode(*decode_custom_mode(custom_mode))


@dataclass(frozen=True, slots=True)
class ControlFlags:
    """The ``vehicle_control_mode`` flags HEARTBEAT.base_mode is built from."""

    manual: bool = False
    attitude: bool = False
    auto: bool = False


def control_flags(nav: NavState, offboard_attitude: bool) -> ControlFlags:
    """Control flags of a nav state.

    In OFFBOARD the attitude flag follows the last ``offboard_control_mode`` (attitude bit of
    the last SET_ATTITUDE_TARGET, latched; never received -> False), which is why PX4 shows
    base_mode 0x01 in Offboard before any setpoint and 0x11 once one arrived.
    """
    if nav.is_auto:
        return ControlFlags(auto=True, attitude=True)
    if nav is NavState.OFFBOARD:
        return ControlFlags(attitude=offboard_attitude)
    if nav is NavState.ACRO:
        return ControlFlags(manual=True)
    return ControlFlags(manual=True, attitude=True)


def base_mode(flags: ControlFlags, armed: bool) -> int:
    """HEARTBEAT.base_mode as ``streams/HEARTBEAT.hpp`` builds it."""
    bm = BaseModeFlag.CUSTOM_MODE_ENABLED
    if armed:
        bm |= BaseModeFlag.SAFETY_ARMED
    if flags.manual:
        bm |= BaseModeFlag.MANUAL_INPUT_ENABLED
    if flags.attitude:
        bm |= BaseModeFlag.STABILIZE_ENABLED
    if flags.auto:
        bm |= (BaseModeFlag.AUTO_ENABLED | BaseModeFlag.STABILIZE_ENABLED
               | BaseModeFlag.GUIDED_ENABLED)
    return int(bm)
