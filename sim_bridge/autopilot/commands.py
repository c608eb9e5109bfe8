"""COMMAND_LONG / COMMAND_INT -> COMMAND_ACK as PX4 answers, plus the SET_MODE message.

Target rules (``mavlink_receiver.cpp``): a command whose target system is neither ours nor 0,
or whose target component is neither ours nor 0, is ignored without an ACK; so is one from our
own sysid/compid.  The ACK is addressed to the sender.  Results as measured on PX4 SITL:

=====================================  ===================================================
400 ARM_DISARM                         0 / 1 (checks failed, not landed); p1 not 0/1 -> 3
176 DO_SET_MODE, SET_MODE message      0 or 1; the ACK is sent twice (PX4 SITL does)
22 NAV_TAKEOFF, 21 NAV_LAND, 20 RTL    0 (LAND always), 1 if the mode cannot run
511 SET_MESSAGE_INTERVAL               0; 4 FAILED for HEARTBEAT, unknown ids, p3/p4/p7 != 0
510 GET_MESSAGE_INTERVAL               MESSAGE_INTERVAL, then 0
512 REQUEST_MESSAGE, 520, 410          the message first, then 0; 2 DENIED if not available
185 DO_FLIGHTTERMINATION               2 DENIED while disarmed
187 DO_SET_ACTUATOR                    0 always (PX4 Commander answers it unconditionally;
                                       the values go to "Peripheral via Actuator Set 1..6")
183 DO_SET_SERVO                       3 UNSUPPORTED (PX4 handles it only as a mission item)
anything else                          3 UNSUPPORTED
=====================================  ===================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.autopilot.commander import FORCE_MAGIC
from sim_bridge.autopilot.modes import (
    BaseModeFlag,
    ModeLookupError,
    NavState,
    nav_state_from_custom_mode,
    nav_state_from_px4_mode,
)
from sim_bridge.autopilot.telemetry import HEARTBEAT_ID, ONE_SHOT_IDS
from sim_bridge.autopilot.types import MavResult

CMD_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM          # 400
CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE                  # 176
CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF                  # 22
CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND                        # 21
CMD_NAV_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH             # 20
CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CMD_GET_MESSAGE_INTERVAL = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL  # 510
CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE          # 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520
CMD_GET_HOME_POSITION = mavlink.MAV_CMD_GET_HOME_POSITION      # 410
CMD_DO_FLIGHTTERMINATION = mavlink.MAV_CMD_DO_FLIGHTTERMINATION  # 185
CMD_DO_SET_ACTUATOR = mavlink.MAV_CMD_DO_SET_ACTUATOR          # 187
CMD_DO_SET_SERVO = mavlink.MAV_CMD_DO_SET_SERVO                # 183


@dataclass(slots=True)
class CommandReply:
    """What a command produces on the link it arrived on, in order: messages, then ACKs."""

    result: MavResult
    messages: list = field(default_factory=list)
    ack_count: int = 1


def _nan_to_zero(v: float) -> float:
    return 0.0 if math.isnan(v) else v


def _int_param(v: float, lo: int, hi: int) -> int | None:
    """Return a command parameter as an integer in [lo, hi] (NaN: 0), or None if it is not one.

    An infinite or huge float would raise in int(), or overflow the field it is echoed in.
    """
    v = _nan_to_zero(v)
    if not math.isfinite(v) or not lo <= v <= hi:
        return None
    return int(v)


_MSG_ID_MAX = 0xFFFF        # MESSAGE_INTERVAL.message_id is a uint16


def execute(vehicle, link, command: int, p: list[float], t_s: float) -> CommandReply:
    """Run one command on ``vehicle``; ``link`` is the receiving link (its stream schedule)."""
    c = vehicle.commander
    kin = vehicle.kin
    if command == CMD_ARM_DISARM:
        if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
            return CommandReply(MavResult.UNSUPPORTED)      # "Unsupported ARM_DISARM param"
        forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
        if round(p[0]) == 1:
            return CommandReply(c.arm(t_s, kin))
        return CommandReply(c.disarm(t_s, forced))
    if command == CMD_DO_SET_MODE:
        return set_mode_from_command(vehicle, p, t_s)
    if command == CMD_NAV_TAKEOFF:
        return CommandReply(c.takeoff(t_s, p[6], kin))
    if command == CMD_NAV_LAND:
        return CommandReply(c.land(t_s, kin))
    if command == CMD_NAV_RTL:
        return CommandReply(c.set_mode(t_s, NavState.RTL, kin))
    if command == CMD_DO_FLIGHTTERMINATION:
        if _nan_to_zero(p[0]) < 0.5:
            return CommandReply(MavResult.ACCEPTED)
        return CommandReply(c.terminate(t_s))
    if command in (CMD_DO_SET_ACTUATOR, CMD_DO_SET_SERVO):
        return CommandReply(vehicle.payload.command(command, p, t_s, c.armed))
    if command == CMD_SET_MESSAGE_INTERVAL:
        msg_id = _int_param(p[0], 0, _MSG_ID_MAX)
        if msg_id is None or msg_id == HEARTBEAT_ID or not link.schedule.known(msg_id) or \
                any(_nan_to_zero(p[k]) != 0 for k in (2, 3, 6)) or not math.isfinite(p[1]):
            return CommandReply(MavResult.FAILED)
        link.schedule.set_interval(msg_id, p[1], t_s)
        return CommandReply(MavResult.ACCEPTED)
    if command == CMD_GET_MESSAGE_INTERVAL:
        msg_id = _int_param(p[0], 0, _MSG_ID_MAX)
        if msg_id is None:
            return CommandReply(MavResult.FAILED)
        reply = mavlink.MAVLink_message_interval_message(
            message_id=msg_id, interval_us=link.schedule.interval_us(msg_id))
        return CommandReply(MavResult.ACCEPTED, [reply])
    if command in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_GET_HOME_POSITION):
        if command == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            msg_id = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif command == CMD_GET_HOME_POSITION:
            msg_id = mavlink.MAVLINK_MSG_ID_HOME_POSITION
        else:
            msg_id = _int_param(p[0], 0, _MSG_ID_MAX)
            if msg_id is None:
                return CommandReply(MavResult.DENIED)
        return request_message(vehicle, link, msg_id, p, t_s)
    return CommandReply(MavResult.UNSUPPORTED)


def request_message(vehicle, link, msg_id: int, p: list[float], t_s: float) -> CommandReply:
    """Answer MAV_CMD_REQUEST_MESSAGE for ``msg_id``: the message once, or DENIED."""
    if msg_id == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
        inner = _int_param(p[1], 0, _MSG_ID_MAX)
        if inner is None:
            return CommandReply(MavResult.DENIED)
        return CommandReply(MavResult.ACCEPTED, [mavlink.MAVLink_message_interval_message(
            message_id=inner, interval_us=link.schedule.interval_us(inner))])
    if msg_id == mavlink.MAVLINK_MSG_ID_PARAM_VALUE or not (
            link.schedule.known(msg_id) or msg_id in ONE_SHOT_IDS):
        return CommandReply(MavResult.DENIED)
    msg = vehicle.factory.build(msg_id, vehicle.snapshot())
    if msg is None:
        return CommandReply(MavResult.DENIED)
    return CommandReply(MavResult.ACCEPTED, [msg])


def set_mode_from_command(vehicle, p: list[float], t_s: float) -> CommandReply:
    """MAV_CMD_DO_SET_MODE: p1 base_mode, p2 custom main mode, p3 custom sub mode."""
    base = _int_param(p[0], 0, 0xFF)
    main, sub = _int_param(p[1], 0, 0xFF), _int_param(p[2], 0, 0xFF)
    if base is None or main is None or sub is None:
        return CommandReply(MavResult.TEMPORARILY_REJECTED, ack_count=2)
    if not base & BaseModeFlag.CUSTOM_MODE_ENABLED:
        # Without the custom flag PX4 maps AUTO -> MISSION and manual flags to manual modes;
        # none of that is supported here (no mission, no RC).
        return CommandReply(MavResult.TEMPORARILY_REJECTED, ack_count=2)
    try:
        nav = nav_state_from_px4_mode(main, sub)
    except ModeLookupError:
        return CommandReply(MavResult.TEMPORARILY_REJECTED, ack_count=2)
    return CommandReply(_change_mode(vehicle, nav, t_s), ack_count=2)


def set_mode_from_message(vehicle, custom_mode: int, base: int, t_s: float) -> CommandReply:
    """SET_MODE (#11): re-published by PX4 as DO_SET_MODE, so the ACK carries command 176."""
    if not base & BaseModeFlag.CUSTOM_MODE_ENABLED:
        return CommandReply(MavResult.TEMPORARILY_REJECTED, ack_count=2)
    try:
        nav = nav_state_from_custom_mode(custom_mode)
    except ModeLookupError:
        return CommandReply(MavResult.TEMPORARILY_REJECTED, ack_count=2)
    return CommandReply(_change_mode(vehicle, nav, t_s), ack_count=2)


def _change_mode(vehicle, nav: NavState, t_s: float) -> MavResult:
    c = vehicle.commander
    if nav is NavState.LAND:
        return c.set_mode(t_s, nav, vehicle.kin, force=True)
    return c.set_mode(t_s, nav, vehicle.kin)
