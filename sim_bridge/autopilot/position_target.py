"""SET_POSITION_TARGET_LOCAL_NED (#84) handled as PX4's mavlink receiver handles it.

As ``mavlink_receiver.cpp`` ``handle_message_set_position_target_local_ned`` does (learned
from its source, not copied):

* Target check: ``target_system`` / ``target_component`` ours or 0, else ignored (the caller).
* Frame ``MAV_FRAME_LOCAL_NED`` (1): every component whose ``type_mask`` IGNORE bit is set
  becomes NaN (= not controlled); ``MAV_FRAME_BODY_NED`` (8): velocity and acceleration are
  rotated by the vehicle's attitude (PX4 tests "any IGNORE bit" of each: one set bit drops
  that whole vector) and position is always NaN; any other frame:
  STATUSTEXT CRITICAL "SET_POSITION_TARGET_LOCAL_NED coordinate frame N unsupported" and the
  message is dropped (no proof of life).
* Yaw (bit 10) and yaw rate (bit 11) become NaN when ignored.
* ``offboard_control_mode``: position / velocity / acceleration = any finite component of
  each.  An acceleration with FORCE_SET (bit 9): STATUSTEXT "... force not supported", dropped.
  Nothing finite at all: STATUSTEXT "SET_POSITION_TARGET_LOCAL_NED invalid", dropped.
  Otherwise the message is proof of life (``COM_OF_LOSS_T``), and its trajectory setpoint is
  published only while the vehicle is in Offboard ("only publish setpoint once in OFFBOARD").
* PX4 copies the floats unchecked: a NaN on the wire is "ignored" just like a mask bit.

Frames: local NED (the vehicle's EKF origin) -> the plant's world ENU via flightcore.frames.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from flightcore.frames import euler_ned_to_enu, euler_zyx_to_rotmat, ned_to_enu
from sim_bridge.autopilot.types import PositionSetpoint

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8


class PositionTargetMask(enum.IntFlag):
    """``POSITION_TARGET_TYPEMASK``: a set bit means "ignore"."""

    X_IGNORE = 1
    Y_IGNORE = 2
    Z_IGNORE = 4
    VX_IGNORE = 8
    VY_IGNORE = 16
    VZ_IGNORE = 32
    AX_IGNORE = 64
    AY_IGNORE = 128
    AZ_IGNORE = 256
    FORCE_SET = 512
    YAW_IGNORE = 1024
    YAW_RATE_IGNORE = 2048


_NAN3 = (math.nan, math.nan, math.nan)
_POS_BITS = (PositionTargetMask.X_IGNORE, PositionTargetMask.Y_IGNORE,
             PositionTargetMask.Z_IGNORE)
_VEL_BITS = (PositionTargetMask.VX_IGNORE, PositionTargetMask.VY_IGNORE,
             PositionTargetMask.VZ_IGNORE)
_ACC_BITS = (PositionTargetMask.AX_IGNORE, PositionTargetMask.AY_IGNORE,
             PositionTargetMask.AZ_IGNORE)


class PositionTargetDropped(ValueError):
    """A message PX4 drops; ``reason`` is the counter key, ``text`` PX4's STATUSTEXT."""

    def __init__(self, reason: str, text: str) -> None:
        super().__init__(text)
        self.reason = reason
        self.text = text


def _masked(mask: int, bits, values) -> tuple[float, float, float]:
    return tuple(math.nan if mask & b else float(v) for b, v in zip(bits, values))  # type: ignore[return-value]


def _body_ned(mask: int, bits, values, r_frd2ned: np.ndarray) -> tuple[float, float, float]:
    if mask & (bits[0] | bits[1] | bits[2]):
        # PX4 tests "any bit" here: one ignored axis drops the whole body-frame vector
        return _NAN3
    v = r_frd2ned @ np.array([float(x) for x in values])
    return float(v[0]), float(v[1]), float(v[2])


def _any_finite(v) -> bool:
    return any(math.isfinite(c) for c in v)


def decode_position_target(msg, t_s: float, local_origin_enu_m, euler_enu_rad,
                           in_offboard: bool) -> PositionSetpoint:
    """Return the setpoint PX4 would publish (world ENU); raise ``PositionTargetDropped``.

    ``local_origin_enu_m``: the vehicle's local NED origin in the plant's world ENU;
    ``euler_enu_rad``: its attitude (FLU in ENU), used by ``MAV_FRAME_BODY_NED``.
    """
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    pos_ned = (msg.x, msg.y, msg.z)
    vel_ned = (msg.vx, msg.vy, msg.vz)
    acc_ned = (msg.afx, msg.afy, msg.afz)
    if frame == MAV_FRAME_LOCAL_NED:
        p = _masked(mask, _POS_BITS, pos_ned)
        v = _masked(mask, _VEL_BITS, vel_ned)
        a = _masked(mask, _ACC_BITS, acc_ned)
    elif frame == MAV_FRAME_BODY_NED:
        # PX4 rotates by its attitude estimate (body FRD -> local NED)
        roll, pitch, yaw = euler_ned_to_enu(*(float(x) for x in euler_enu_rad))
        r = euler_zyx_to_rotmat(roll, pitch, yaw)
        p = _NAN3
        v = _body_ned(mask, _VEL_BITS, vel_ned, r)
        a = _body_ned(mask, _ACC_BITS, acc_ned, r)
    else:
        raise PositionTargetDropped(
            "unsupported_frame",
            f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported\t")
    yaw_ned = math.nan if mask & PositionTargetMask.YAW_IGNORE else float(msg.yaw)
    yaw_rate_ned = math.nan if mask & PositionTargetMask.YAW_RATE_IGNORE else float(msg.yaw_rate)
    position, velocity, acceleration = _any_finite(p), _any_finite(v), _any_finite(a)
    if acceleration and mask & PositionTargetMask.FORCE_SET:
        raise PositionTargetDropped("force_not_supported",
                                    "SET_POSITION_TARGET_LOCAL_NED force not supported\t")
    if not (position or velocity or acceleration):
        raise PositionTargetDropped("invalid", "SET_POSITION_TARGET_LOCAL_NED invalid\t")
    origin = np.asarray(local_origin_enu_m, dtype=float)
    pos_enu = ned_to_enu(p) + origin            # NaN stays NaN
    vel_enu, acc_enu = ned_to_enu(v), ned_to_enu(a)
    # yaw: NED heading from North clockwise -> ENU yaw from East counter-clockwise
    yaw_enu = math.nan if math.isnan(yaw_ned) else euler_ned_to_enu(0.0, 0.0, yaw_ned)[2]
    return PositionSetpoint(
        t_s=t_s, pos_enu_m=_t3(pos_enu), vel_enu_m_s=_t3(vel_enu), acc_enu_m_s2=_t3(acc_enu),
        yaw_enu_rad=yaw_enu, yaw_rate_enu_rad_s=-yaw_rate_ned,
        position=position, velocity=velocity, acceleration=acceleration,
        in_offboard=in_offboard, stamp_ms=int(msg.time_boot_ms))


def _t3(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])
