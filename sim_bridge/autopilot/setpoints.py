"""SET_ATTITUDE_TARGET (#82) handled as PX4's ``handle_message_set_attitude_target`` does.

* Target check: ``target_system`` is ours or 0 and ``target_component`` is ours or 0, else the
  message is ignored (counted as ``wrong_target``).
* ``type_mask``: attitude branch if ATTITUDE_IGNORE (128) is clear; rates branch if neither
  ROLL_RATE_IGNORE (1) nor PITCH_RATE_IGNORE (2) is set (the yaw bit is not part of the test);
  neither -> no proof of life, nothing published (counted as ``no_attitude_or_rates``).
  Attitude wins over rates (``control_mode.cpp`` priority), so mask 0 flies attitude.
* Thrust: scalar ``thrust`` via ``fill_thrust`` (quadrotor: ``thrust_body = (0, 0, -thrust)``),
  or ``thrust_body`` verbatim when THRUST_BODY_SET (32) is set (attitude branch only),
  or zero with THROTTLE_IGNORE (64).
* Frames: ``q`` maps body FRD to local NED; converted to the plant's ENU/FLU Euler angles with
  ``companion.frames``.  Normalised thrust -> force through PX4's linear hover model,
  ``thrust_n = T_norm * m * g / MPC_THR_HOVER``.

Deliberately stricter than PX4 (which copies ``q`` unchecked): NaN/inf fields, a quaternion
whose norm is off by more than ``Q_NORM_TOLERANCE`` and thrust outside [0, 1] are rejected,
counted by reason, never applied and do not count as proof of life.
"""

from __future__ import annotations

import enum
import math
import struct

from flightcore.frames import frd_to_flu, q_frd2ned_to_q_flu2enu, quat_to_euler_zyx
from sim_bridge.autopilot.types import OffboardSetpoint

Q_NORM_TOLERANCE = 1e-2


class AttitudeTargetMask(enum.IntFlag):
    """``ATTITUDE_TARGET_TYPEMASK``."""

    BODY_ROLL_RATE_IGNORE = 1
    BODY_PITCH_RATE_IGNORE = 2
    BODY_YAW_RATE_IGNORE = 4
    THRUST_BODY_SET = 32
    THROTTLE_IGNORE = 64
    ATTITUDE_IGNORE = 128


class SetpointRejected(ValueError):
    """A SET_ATTITUDE_TARGET that is not applied; ``reason`` is the counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


_THRUST_BODY = struct.Struct("<3f")
_THRUST_BODY_OFFSET = 39   # bytes: the base payload of SET_ATTITUDE_TARGET; extension follows


def raw_payload(msg) -> bytes:
    """Return the payload bytes as received (pymavlink's ``get_payload`` is offset for v2)."""
    buf = bytes(msg.get_msgbuf() or b"")
    if not buf:
        return b""
    header = 10 if buf[0] == 0xFD else 6
    return buf[header:header + buf[1]]


def thrust_body_from_payload(payload: bytes) -> tuple[float, float, float]:
    """Decode the MAVLink 2 extension ``thrust_body`` (pymavlink's common dialect does not).

    MAVLink 2 trims trailing zero bytes, so a short payload means zeros.
    """
    ext = bytes(payload[_THRUST_BODY_OFFSET:_THRUST_BODY_OFFSET + 12]).ljust(12, b"\0")
    return _THRUST_BODY.unpack(ext)


def target_ok(target_system: int, target_component: int, own_sysid: int, own_compid: int) -> bool:
    """PX4's ``evaluate_target_ok``: own id or broadcast 0, for both system and component."""
    return target_system in (0, own_sysid) and target_component in (0, own_compid)


def decode_set_attitude_target(msg, t_s: float, mass_kg: float, gravity_m_s2: float,
                               hover_thrust: float,
                               thrust_full_n: float | None = None) -> OffboardSetpoint:
    """Validate and convert a SET_ATTITUDE_TARGET; raise ``SetpointRejected`` if refused.

    The caller has already done the target check.  ``thrust_full_n``: collective thrust at
    normalised thrust 1 for a thrust model linear in the motor command (the ``px4`` inner
    loop, as PX4 SIH: ``thrust_n = T_norm * 4 T_max``); None: the hover model above.
    """
    if thrust_full_n is None and not (math.isfinite(hover_thrust) and hover_thrust > 0.0):
        # MPC_THR_HOVER set to 0 / negative over PARAM_SET: no force can be computed
        raise SetpointRejected("bad_hover_thrust", f"MPC_THR_HOVER = {hover_thrust}")
    mask = AttitudeTargetMask(int(msg.type_mask) & 0xE7)
    attitude = not (mask & AttitudeTargetMask.ATTITUDE_IGNORE)
    body_rates = not (mask & (AttitudeTargetMask.BODY_ROLL_RATE_IGNORE
                              | AttitudeTargetMask.BODY_PITCH_RATE_IGNORE))
    if not attitude and not body_rates:
        raise SetpointRejected("no_attitude_or_rates", f"type_mask 0x{int(msg.type_mask):02x}")

    # Thrust (normalised, z-up collective).
    if attitude and mask & AttitudeTargetMask.THRUST_BODY_SET:
        tb = thrust_body_from_payload(raw_payload(msg))
        if not all(math.isfinite(v) for v in tb):
            raise SetpointRejected("nan", "thrust_body")
        thrust_norm = -tb[2]
    elif mask & AttitudeTargetMask.THROTTLE_IGNORE:
        thrust_norm = 0.0
    else:
        thrust_norm = float(msg.thrust)
    if not math.isfinite(thrust_norm):
        raise SetpointRejected("nan", "thrust")
    if not 0.0 <= thrust_norm <= 1.0:
        raise SetpointRejected("thrust_out_of_range", f"{thrust_norm}")

    q = None
    euler = None
    if attitude:
        q = (float(msg.q[0]), float(msg.q[1]), float(msg.q[2]), float(msg.q[3]))
        if not all(math.isfinite(v) for v in q):
            raise SetpointRejected("nan", "q")
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > Q_NORM_TOLERANCE:
            raise SetpointRejected("quaternion_not_unit", f"|q| = {norm:.4f}")
        roll, pitch, yaw = quat_to_euler_zyx(q_frd2ned_to_q_flu2enu(q))
        euler = (roll, pitch, yaw)

    rates_frd = [float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)]
    ignore = (AttitudeTargetMask.BODY_ROLL_RATE_IGNORE, AttitudeTargetMask.BODY_PITCH_RATE_IGNORE,
              AttitudeTargetMask.BODY_YAW_RATE_IGNORE)
    for k in range(3):
        if mask & ignore[k]:
            rates_frd[k] = 0.0       # PX4 publishes NaN (= "no setpoint"); the plant holds 0
        elif not math.isfinite(rates_frd[k]):
            raise SetpointRejected("nan", "body rate")
    rates_flu = frd_to_flu(rates_frd)

    return OffboardSetpoint(
        t_s=t_s, attitude=attitude, body_rates=body_rates, q_frd2ned_wxyz=q, euler_enu_rad=euler,
        body_rates_frd_rad_s=(rates_frd[0], rates_frd[1], rates_frd[2]),
        body_rates_flu_rad_s=(float(rates_flu[0]), float(rates_flu[1]), float(rates_flu[2])),
        thrust_norm=thrust_norm,
        thrust_n=(thrust_norm * thrust_full_n if thrust_full_n is not None
                  else thrust_norm * mass_kg * gravity_m_s2 / hover_thrust),
        stamp_ms=int(msg.time_boot_ms))
